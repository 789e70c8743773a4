"""The paper's measurement on random obstacle fields: timed runs with a sideways shift on collision.

A run drives from a start until the finish line, the run cap or leaving the mapped area. On every
collision the timer stops and the robot stops with it; it backs straight off (forward off what
it touched behind its centre) and is shifted sideways (first to the side whose perceived rays
are more open; the move must be clear all the way, as a driven manoeuvre's would be), then
robot and timer restart. The run's
time is the timed driving only; an unfinished run scores the cap (so it can be averaged), and
one that drove out of the mapped area is marked ``left_area``. A collision is what
``collision`` names: by default any contact of the robot with an obstacle, since in the paper's
measured runs people stopped the timer on each collision (the front bumper detects collisions
only "when the robot is running fully autonomously"); ``bumper`` counts bumper presses only.
Either way a run also counts its contacts (episodes of consecutive control ticks in which any
part of the robot touched an obstacle) and its bumper presses, and sorts its collisions by how
the robot approached them (:func:`approach_kind`, the paper's known failure modes).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pydantic import Field

from experiments.config import StrictModel
from sim.lagr.sim import Collision, Drive, LagrSim, Policy, contact_episodes, drive


class Protocol(StrictModel):
    """Timing and the collision manoeuvre (our choices where the paper is silent)."""

    control_hz: float = Field(8.0, gt=0)
    collision: Collision = "contact"  # what stops the timer: any contact, or the bumper only
    run_cap_s: float = Field(60.0, gt=0)  # timed seconds; an unfinished run scores this
    max_collisions: int = Field(10, ge=1)  # give up the run after this many
    back_s: float = Field(1.0, ge=0)  # reverse this long at back_m_s after a collision
    back_m_s: float = Field(0.4, gt=0)
    shift_m: float = Field(1.0, ge=0)  # then move this far sideways
    # The sideways move must be clear all the way (the footprint checked every shift_step_m),
    # as a driven manoeuvre's would be. It tries the more open side first (ranges left vs
    # right); the paper says only "a consistent maneuver to shift the robot sideways".
    shift_step_m: float = Field(0.05, gt=0)
    # When no sideways move is clear, back off again and retry, up to this many back-offs in
    # all: restarting where the shift failed would repeat the same collision.
    shift_backoffs: int = Field(3, ge=1)
    start_jitter_m: float = Field(0.2, ge=0)  # runs from one start differ by this much (+-)
    # How a collision was approached (approach_kind), judged over the last approach_s before it
    # from the turn rates of at least approach_turn_rad_s (a report only; the paper names the
    # failure modes but gives no rule).
    approach_s: float = Field(1.5, gt=0)
    approach_turn_rad_s: float = Field(0.3, gt=0)


APPROACHES = ("oscillating", "straight", "turning")


def window_kinds(d: Drive, window_s: float, turn_rad_s: float) -> list[str]:
    """For every control tick of a drive, how the robot drove over the *window_s* up to it, in
    the terms of the paper's known failure modes, from the turn rates w: ``oscillating`` when
    turns of at least *turn_rad_s* both ways occur ("near-identical perceptions paired with
    opposite commands ... the robot drives straight into the obstacle"), ``straight`` when no
    turn reaches it (the grooves: "the nearest matches ... usually say drive straight"), else
    ``turning`` (one steady turn)."""
    t = np.array([p[0] for p in d.path])
    w = np.array([p[5] for p in d.path])
    first = np.searchsorted(t, t - window_s)  # each window's first tick
    # Turns each way in ticks first..k, from running counts.
    left = np.concatenate(([0], np.cumsum(w >= turn_rad_s)))
    right = np.concatenate(([0], np.cumsum(w <= -turn_rad_s)))
    k = np.arange(len(t))
    n_left, n_right = left[k + 1] - left[first], right[k + 1] - right[first]
    return ["oscillating" if a and b else "turning" if a or b else "straight"
            for a, b in zip(n_left, n_right, strict=True)]


def approach_kind(d: Drive, window_s: float, turn_rad_s: float) -> str:
    """How a drive that ended in a collision approached it: :func:`window_kinds` at its last
    tick."""
    return window_kinds(d, window_s, turn_rad_s)[-1]


def shift_manoeuvre(sim: LagrSim, p: Protocol) -> str:
    """Back off (forward, when what it touched is behind its centre), then shift sideways to
    the more open side (the other side, half as far, if the footprint would overlap an
    obstacle on the way, other than one it already touches and slides off); if none is clear,
    back off again (``shift_backoffs`` in all). Returns the side taken ('left', 'right',
    'none': it stays at the last back-off)."""
    robot = sim.robot
    robot.halt()  # the collision stopped it
    away = -1.0 if robot.contact_ahead() else 1.0  # a rear corner that swung into it: forward
    for _ in range(p.shift_backoffs):
        if p.back_s > 0:
            sim.advance(away * p.back_m_s, 0.0, int(round(p.back_s * robot.p.physics_hz)))
            robot.halt()
        x, y, th = robot.pose
        start = robot.obstacles_touched()  # what it still touches it may slide off
        ranges, angles = sim.ranges(), sim.p.rays.angles()
        first = 1.0 if ranges[angles > 0].mean() >= ranges[angles < 0].mean() else -1.0
        for side, frac in ((first, 1.0), (-first, 1.0), (first, 0.5), (-first, 0.5)):
            if _shift_clear(sim, (x, y, th), side * frac * p.shift_m, start, p):
                return "left" if side > 0 else "right"
        robot.reset((x, y, th))
    return "none"


def _shift_clear(sim: LagrSim, pose: tuple[float, float, float], d: float, start: set,
                 p: Protocol) -> bool:
    """Move the robot *d* m sideways (left positive) from *pose*, checking the footprint on
    the way (every ``shift_step_m``): on the way it may still touch what it touched at the
    start (*start*), at the end nothing. True if the move was clear; the robot is then at its
    end, else somewhere on the way."""
    robot, (x, y, th) = sim.robot, pose
    n = max(1, int(np.ceil(abs(d) / p.shift_step_m)))
    for f in np.arange(1, n + 1) / n:  # the end pose last, so a clear move ends there
        robot.reset((x - f * d * np.sin(th), y + f * d * np.cos(th), th))
        if robot.obstacles_touched() - (start if f < 1 else set()):
            return False
    return True


def timed_run(sim: LagrSim, policy: Policy, p: Protocol,
              on_restart: Callable[[], None] | None = None) -> tuple[dict, list[Drive]]:
    """One measured run from the robot's current pose; returns (result row, drives).

    The result has the timed seconds (driving only), collisions, contacts (counted per drive,
    so each collision is at least one), finished, and the untimed seconds spent in manoeuvres.
    *on_restart* is called after each manoeuvre (controller reset).
    """
    timed, collisions, drives = 0.0, 0, []
    manoeuvre = 0.0
    while timed < p.run_cap_s - 1e-9:
        t0 = sim.time_s
        d = drive(sim, policy, control_hz=p.control_hz, until_s=t0 + p.run_cap_s - timed,
                  stop_on=p.collision)
        timed += sim.time_s - t0
        drives.append(d)
        if not d.collided(p.collision):
            break
        collisions += 1
        if collisions >= p.max_collisions:
            break
        t1 = sim.time_s
        shift_manoeuvre(sim, p)
        manoeuvre += sim.time_s - t1
        if on_restart is not None:
            on_restart()
    # Beside the collisions' approaches, every tick's: what the robot's driving is like anyway.
    windows = [window_kinds(d, p.approach_s, p.approach_turn_rad_s) for d in drives]
    kinds = [w[-1] for w, d in zip(windows, drives, strict=True) if d.collided(p.collision)]
    ticks = [k for w in windows for k in w]
    finished = bool(drives[-1].finished)
    # Neither finished, nor stopped by the cap or the collision limit: it left the mapped area.
    left = not finished and not drives[-1].collided(p.collision) \
        and timed < p.run_cap_s - 1e-9
    return {"time_s": timed if finished else p.run_cap_s, "driven_s": timed,
            "collisions": collisions, "contacts": sum(contact_episodes(d) for d in drives),
            "bumper": sum(int(d.bumped) for d in drives),
            "finished": int(finished), "left_area": int(left),
            "manoeuvre_s": manoeuvre, **{f"approach_{k}": kinds.count(k) for k in APPROACHES},
            **{f"ticks_{k}": ticks.count(k) for k in APPROACHES}}, drives
