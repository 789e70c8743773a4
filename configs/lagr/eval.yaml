# lagr eval: the random-obstacle-field comparison (Tables II-IV, Figs 8-9), the paper's proposed
# fixes measured, and scorecards of the other behaviours' saved models.
seed: 0
worlds: configs/lagr/worlds.yaml
training_courses: 4     # courses 3-6: measured, then corrective training
test_courses: 2         # courses 7-8: measured, no further training
runs_per_start: 2       # 5 starts x 2 runs = 10 runs per course (the paper's courses 7-8)
obstacles:              # as configs/lagr/train.yaml's obstacles section
  record_hz: 3.0
  max_session_s: 90.0
  # initial_courses / courses are not used here: the course numbering above decides them.
  # collision: the trainer interrupts on any contact of the robot with an obstacle
  # ("every time the robot collided"); `bumper` would interrupt on bumper presses only
  corrective: {initial_courses: 2, courses: 4, max_attempts: 4, successes: 2, demo_s: 5.0,
               collision: contact}
learner: {n_components: 6, n_bins: 8, n_neighbors: 1, use_speed: false, hysteresis: 0.0,
          control_hz: 8.0}
variants:               # the paper's learner, then its proposed fixes one at a time
  paper: {}
  knn5: {learner: {n_neighbors: 5}}
  hysteresis: {learner: {hysteresis: 0.5, hysteresis_candidates: 5}}
  speed: {learner: {use_speed: true, speed_scale: 3.0}}
  dagger: {dagger: true}
  # the paper's future work (after Chernova & Veloso 2007): in corrective training the learner
  # also asks for a demonstration when farther from its nearest example than 95% of its
  # examples are from theirs (Corrective.request_quantile)
  confident: {request_quantile: 0.95}
  # beyond the paper: a learner that generalises (gradient-boosted commands, learn/lagr/boosted.py)
  # trained by the same protocol, its corrective demonstrations following its own failures
  boost: {learner: {kind: boost}}
protocol:
  control_hz: 8.0
  # what stops the timer: any contact (the people timing the paper's runs counted collisions;
  # the bumper detects them only when the robot runs fully autonomously) or `bumper`
  collision: contact
  run_cap_s: 60.0
  max_collisions: 10
  back_s: 1.0
  back_m_s: 0.4
  shift_m: 1.0           # first to the more open side (the paper: "shift ... sideways")
  start_jitter_m: 0.2
# Hand-coded voting behaviour: tuned once (docs/deviations-lagr.md), then frozen.
# Tuning: obstacle fields from rng seeds 1000-1001 only (4 courses x 5 starts), a handful of
# settings tried by hand; the evaluation's courses come from other seeds.
voting: {n_directions: 37, goal_weight: 1.0, avoid_weight: 1.0, avoid_window_deg: 20.0,
         clear_weight: 1.5, lookahead_m: 3.0, veto_m: 0.4, margin_m: 0.35, cruise_m_s: 1.0,
         turn_gain: 3.0}
bootstrap_resamples: 2000
confidence: 0.9
scorecards: {behaviours: [slalom, stealth, path, general], courses: 3, run_cap_s: 120.0}
# the paper's learner and the hand-coded robot again with these seeds (new courses, training
# and runs, as `lagr eval --seed S` would draw them), reported beside `seed` (seeds.csv)
more_seeds: []
# beyond the paper: who else could drive the paper's learner's measured runs, on its training
# (the same runs, on seed and every more_seeds seed; drivers.csv): the trainer deciding from the
# learner's rays only (operator_rays), 1-NN on every ray (raw), gradient boosting (boost)
drivers: [operator_rays, raw, boost]
scales:
  smoke:
    training_courses: 1
    test_courses: 0
    runs_per_start: 1
    starts: 2
    obstacles: {max_session_s: 25.0,
                corrective: {courses: 1, max_attempts: 1}}
    run_variants: [paper, dagger]
    protocol: {run_cap_s: 30.0}
    bootstrap_resamples: 200
    scorecards: {courses: 1, run_cap_s: 25.0, behaviours: [slalom, path]}
  quick:
    runs_per_start: 1
    # no other draws at quick scale: each cost about a quarter of the run (its drivers retrain
    # the learner), which quick's time budget has not got; paper scale draws four
  paper:
    scorecards: {courses: 10}   # 10 slalom / stealth / path runs, 30 general
    more_seeds: [1, 2, 3, 4]
