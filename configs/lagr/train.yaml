# lagr train: the synthetic trainer teaches the paper's five behaviours (Table I, Figs 4-7, 11).
seed: 0
worlds: configs/lagr/worlds.yaml
course_setup_s: 300.0     # operator time to set up / rearrange a course (our assumption)
run_reset_s: 45.0         # operator time to bring the robot back to a start (our assumption)
demo_run_s: 120.0         # cap of each autonomous run of the final models on fresh courses
# what those runs do on a collision: lagr eval's measured-run manoeuvre (back off, shift sideways;
# the paper's robot "running fully autonomously" makes "a similar automatic maneuver")
protocol: {collision: contact, back_s: 1.0, back_m_s: 0.4, shift_m: 1.0, max_collisions: 10}
learner: {n_components: 6, n_bins: 8, n_neighbors: 1, use_speed: false, hysteresis: 0.0,
          control_hz: 8.0}
behaviours:
  # The paper's corrective training (obstacle fields, and every behaviour,
  # docs/lagr.md): trainer sessions on `initial_courses`, then `courses` fresh
  # courses on which the learner drives and, "every time the robot collided with an obstacle",
  # is backed away while the trainer demonstrates for `demo_s`; on after `successes` clean runs
  # or `max_attempts`. `collision`: any contact interrupts (`bumper`: bumper presses only).
  # Instances are an outcome.
  obstacles:
    record_hz: 3.0
    max_session_s: 90.0
    corrective: &corrective {initial_courses: 2, courses: 6, max_attempts: 4, successes: 2,
                             demo_s: 5.0, collision: contact}
  slalom:
    record_hz: 3.0
    # The paper trained slalom "until it was successful in navigating new and unseen slalom
    # courses", running the robot autonomously to find where it needed more training: the
    # obstacle fields' corrective protocol, and the trainer also takes over (no back-away) when
    # the robot is 0.8 m off its zigzag, about to skip a barrel. Instances are an outcome.
    corrective: {<<: *corrective, off_route_m: 0.8}
    sim: {rays: {n_rays: 70, spread_deg: 210.0, max_range_m: 5.0}}
    trainer: {slalom_offset_m: 1.1, lookahead_m: 1.0, free_weight: 0.0}
  stealth:
    record_hz: 10.0
    # the trainer also takes over (no back-away) 2 m from the edge of the mapped area, about to
    # drive off the course: collisions alone never showed it the learner's way off the field
    corrective: {<<: *corrective, edge_m: 2.0}
    sim: {rays: {n_rays: 60, spread_deg: 180.0, max_range_m: 10.0}, perception: {range_m: 12.0}}
    trainer: {clearance_m: 0.9}  # aims kept this far from obstacles while following cover
  path:
    record_hz: 3.0
    corrective: *corrective
    trainer: {aim: route}
  general:
    record_hz: 3.0
    corrective: *corrective
    # the goal the learner sees (the route is hidden); no pull toward it while the way there is
    # blocked within 2.5 m, so the operator follows walls out of cul-de-sacs (the paper's general
    # behaviour) instead of being drawn back in
    trainer: {aim: goal, goal_open_m: 2.5}
scales:
  smoke:
    demo_run_s: 25.0
    demo_courses: 1
    loo_components: [1, 2, 6]
    timing_repeats: 2
    behaviours:
      slalom: {max_session_s: 25.0,
               corrective: {initial_courses: 1, courses: 1, max_attempts: 1}}
      stealth: {max_session_s: 10.0,
                corrective: {initial_courses: 1, courses: 1, max_attempts: 1}}
      path: {max_session_s: 25.0,
             corrective: {initial_courses: 1, courses: 1, max_attempts: 1}}
      obstacles: {max_session_s: 25.0,
                  corrective: {initial_courses: 1, courses: 1, starts: 1, max_attempts: 1}}
      general: {max_session_s: 25.0,
                corrective: {initial_courses: 1, courses: 1, starts: 1, max_attempts: 1}}
  quick: {}
  paper: {}
