"""The simulated human player: a scripted teacher that stands in for the paper's 50 human games.

It knows the board (privileged knowledge, as a human who has played it does): a route of
waypoints, each reached by rolling freely (``guide``), held against a wall (``wall``) or into a
corner where it waits for the marble to settle (``corner``). Human-like limits: it sees the board
with a reaction delay of 0.1-0.2 s and some position noise, compensates the delay by predicting
the marble forward with the tilt rates it meant to apply since (people do), turns the board at a
limited rate, and plays at a pace that varies from game to game.

Its feedback law is what a learner has to recover from its games, so it must show in them:
the hand turns the board at a rate proportional to the
difference between the tilt it wants (from the marble's speed error) and the tilt it believes
the board has (the delayed view of the board plus what it meant to do since), with a time
constant of 0.12-0.22 s; the hand errs on the executed rate (a per-game gain error and a
correlated tremor), and the eye then sees the board off and corrects it. Games start a little
apart (``start_noise_cm``) and guide waypoints vary from game to game (``route_noise_cm``).
(An earlier teacher, a stiff servo with the tremor on the wanted tilt, and variants of this one
measured for why the cloned Guide falls are in the journal:
``docs/journal/2026-12-25-removed-maze-knobs.md``.)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from pydantic import field_validator

from common.params import Params

from .board import Board
from .game import MazeGames
from .physics import G_CM_S2, ROLLING


class TeacherParams(Params):
    """Ranges from which each game's human-like traits are drawn (uniform)."""

    delay_s: tuple[float, float] = (0.10, 0.20)
    pace_cm_s: tuple[float, float] = (4.5, 5.9)  # cruising speed on guide legs
    wall_pace_cm_s: tuple[float, float] = (3.7, 5.1)
    velocity_gain: tuple[float, float] = (4.0, 5.5)  # 1/s: how hard speed errors are corrected
    tilt_rate_rad_s: tuple[float, float] = (0.8, 1.2)  # hand speed
    max_tilt_rad: float = 0.10  # people rarely use the full 0.14 rad
    eye_noise_cm: tuple[float, float] = (0.02, 0.08)
    brake_cm_s2: float = 12.0  # planned deceleration into a waypoint
    press_rad: float = 0.035  # tilt toward the wall on wall legs
    cross_gain: float = 2.0  # 1/s: pull back onto the straight line between waypoints
    capture_cm: float = 1.0
    wall_reach_cm: float = 0.8  # a wall leg presses only once the marble is this close to a wall
    settle_speed_cm_s: float = 1.0  # corner: marble counts as still below this speed ...
    settle_s: float = 0.2  # ... for this long
    hand_lag_s: tuple[float, float] = (0.12, 0.22)  # time constant of the tilt servo
    hand_gain_error: float = 0.15  # executed/intended rate - 1, per game, up to +-
    tremor_rad_s: tuple[float, float] = (0.01, 0.03)  # executed-rate tremor (std)
    tremor_s: float = 0.15  # correlation time of the tremor
    start_noise_cm: float = 0.3  # games start up to this far from the board's start
    route_noise_cm: float = 0.25  # guide waypoints moved up to this far, per game
    # How the hand moves (module doc): "continuous", a servo of the believed tilt
    # toward the wanted one at every step; "intermittent", at decision instants decision_s
    # apart it picks a tilt from what it sees, moves there in one minimum-jerk submovement of
    # submovement_s (longer if the hand's speed needs it), and holds it until the next one.
    control: Literal["continuous", "intermittent"] = "continuous"
    decision_s: tuple[float, float] = (0.20, 0.35)  # intermittent: between decisions, each
    submovement_s: tuple[float, float] = (0.12, 0.20)  # intermittent: per submovement
    aim_error: float = 0.08  # intermittent: a submovement's end misses by this x its size (std)
    hold_gain: float = 1.0  # intermittent: speed errors corrected at most at this / hold (1/s)
    lead: bool = True  # intermittent: decide for the marble as it will be when the move acts

    @field_validator("*")
    @classmethod
    def _range(cls, value: float | tuple[float, float]) -> float | tuple[float, float]:
        # Every trait is a non-negative amount and a range is (low, high): uniform(high, low)
        # would silently draw from the swapped range.
        if isinstance(value, str):  # the Literal choices
            return value
        values = value if isinstance(value, tuple) else (value,)
        if any(v < 0 for v in values):
            raise ValueError(f"must not be negative, got {value}")
        if isinstance(value, tuple) and value[0] > value[1]:
            raise ValueError(f"the range's low {value[0]:g} is above its high {value[1]:g}")
        return value


@dataclass(frozen=True)
class Waypoint:
    at: np.ndarray
    mode: str
    press: np.ndarray  # unit vector into the corner (corner legs), zeros otherwise


def plan_route(board: Board, games: MazeGames) -> list[Waypoint]:
    """The teacher's route: the board's own plan, else guide points along the path line.

    A corner presses toward every wall the marble touches there; a wall leg presses toward
    whichever wall is nearest the marble as it rolls (see ``Teacher.act``).
    """
    if board.spec.teacher_route:
        steps = [(np.asarray(s.at, float), s.mode) for s in board.spec.teacher_route]
    else:
        pts = _simplify(games.path, tol=0.6)
        steps = [(p, "guide") for p in pts[1:]]
    out = []
    for at, mode in steps:
        press = np.zeros(2)
        if mode == "corner":
            d, pts = board.wall_surfaces(at[None])
            touching = d[0] < board.spec.marble_radius_cm + 0.3
            v = (pts[0, touching] - at).sum(0)
            press = v / max(np.linalg.norm(v), 1e-9)
        out.append(Waypoint(at, mode, press))
    goal = board.goal_center
    if np.linalg.norm(out[-1].at - goal) > board.spec.goal.radius:
        out.append(Waypoint(goal, "guide", np.zeros(2)))
    return out


def _simplify(poly: np.ndarray, tol: float) -> np.ndarray:
    """Ramer-Douglas-Peucker polyline simplification."""
    if len(poly) < 3:
        return poly
    a, b = poly[0], poly[-1]
    ab = b - a
    n = np.linalg.norm(ab)
    rel = poly - a
    dist = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / n if n > 0 else np.linalg.norm(rel, 1)
    i = int(np.argmax(dist))
    if dist[i] <= tol:
        return np.stack([a, b])
    return np.concatenate([_simplify(poly[: i + 1], tol)[:-1], _simplify(poly[i:], tol)])


class Teacher:
    """One game's player. ``act(observed_state)`` returns tilt rates (rad/s) for this step."""

    def __init__(self, games: MazeGames, params: TeacherParams, rng: np.random.Generator,
                 start: np.ndarray | None = None):
        self.games = games
        self.p = p = params
        self.dt = games.dt
        u = rng.uniform
        self.delay = max(1, int(round(u(*p.delay_s) / self.dt)))
        self.pace = u(*p.pace_cm_s)
        self.wall_pace = u(*p.wall_pace_cm_s)
        self.kv = u(*p.velocity_gain)
        self.rate = u(*p.tilt_rate_rad_s)
        u()  # once the stiff servo's shaky hand (removed): still drawn, so later draws stay
        self.eye_noise = u(*p.eye_noise_cm)
        self.rng = rng
        self.reach_cm = games.board.spec.marble_radius_cm + p.wall_reach_cm
        self.route = plan_route(games.board, games)
        self.lag = u(*p.hand_lag_s)
        self.gain = 1.0 + u(-p.hand_gain_error, p.hand_gain_error)
        self.tremor = u(*p.tremor_rad_s)
        # The tremor is an AR(1) with correlation time tremor_s and stationary std tremor.
        self.tremor_a = np.exp(-self.dt / p.tremor_s)
        self.tremor_sd = self.tremor * np.sqrt(1 - self.tremor_a * self.tremor_a)
        self.route = [replace(w, at=w.at + _in_disc(rng, p.route_noise_cm))
                      if w.mode == "guide" and k < len(self.route) - 1 else w
                      for k, w in enumerate(self.route)]
        self.route_d = games.field(np.stack([w.at for w in self.route]))
        self.leg = 0
        # where this game starts (*start*: a game it watches rather than plays, see intended)
        self.leg_start = games.state()[0, 0:2].copy() if start is None else \
            np.array(start[0:2], dtype=float)
        self.settled = 0.0
        self.tilt = np.zeros(2)  # what the hand currently holds (it knows its own hand)
        self.seen: deque[np.ndarray] = deque(maxlen=self.delay + 1)
        self.tilts: deque[np.ndarray] = deque(maxlen=self.delay)
        self.meant: deque[np.ndarray] = deque(maxlen=self.delay)  # intended rates since `seen`
        self.err = np.zeros(2)  # the hand's tremor on the executed rate
        self.intermittent = p.control == "intermittent"
        self.next_decision = 0.0  # intermittent: s until the next decision
        self.hold_s = u(*p.decision_s) if self.intermittent else 0.0  # ... and the hold after it
        self.last_state: np.ndarray | None = None  # intermittent: to see the marble moved
        self.move = np.zeros(2)  # intermittent: the submovement's size (rad) ...
        self.move_s, self.move_t = 0.0, 0.0  # ... its duration and how far into it (s)
        # DART (set_perturbation): noise added to the executed rate, unknown to the teacher
        self.perturb: tuple[np.ndarray, np.random.Generator] | None = None
        self.intended_rate = np.zeros(2)  # the last rate its hand gave, before that noise

    def _predict(self, seen: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Roll the delayed observation forward with the tilts applied since (no walls)."""
        pos, vel = seen[0:2].copy(), seen[2:4].copy()
        for tilt in self.tilts:
            vel += ROLLING * G_CM_S2 * np.sin(tilt) * self.dt
            pos += vel * self.dt
        return pos, vel

    def _advance_leg(self, pos: np.ndarray) -> None:
        """Skip waypoints the marble is already past (after overshoot or being moved forward)."""
        d = float(self.games.field(pos))
        while self.leg < len(self.route) - 1 and self.route_d[self.leg] > d + 1.5:
            self.leg += 1
            self.leg_start = pos.copy()

    def act(self, state: np.ndarray) -> np.ndarray:
        """Tilt rates for this step given the true current state (the teacher sees it late)."""
        noisy = state.copy()
        noisy[0:2] += self.rng.normal(0.0, self.eye_noise, 2)
        if self.intermittent and self._moved(state):
            self._restart(noisy)
        self.seen.append(noisy)
        seen = self.seen[0]  # what reached the eye `delay` steps ago
        pos, vel = self._predict(seen)
        # The intermittent hand holds a tilt until its next decision, so it asks of the tilt
        # only what that hold can give: the speed error made good over the hold, not faster.
        gain = min(self.kv, self.p.hold_gain / self.hold_s) if self.intermittent else self.kv
        if self.intermittent and self.p.lead:
            # ... and it chooses for the marble as it will be once the move takes effect,
            # halfway through it: rolling on under the tilt it holds now
            lead = 0.5 * float(np.mean(self.p.submovement_s))
            vel = vel + ROLLING * G_CM_S2 * np.sin(self.tilt) * lead
            pos = pos + vel * lead
        want_tilt = self._want_tilt(pos, vel, seen[2:4], gain)
        # The tilt it believes: the board as seen `delay` steps ago, plus what it meant to do
        # since (``meant`` holds those steps).
        believed = seen[4:6] + sum(self.meant, np.zeros(2)) * self.dt
        meant = self._submovement(want_tilt, believed) if self.intermittent else \
            np.clip((want_tilt - believed) / self.lag, -self.rate, self.rate)
        self.err = self.tremor_a * self.err + self.rng.normal(0.0, self.tremor_sd, 2)
        self.meant.append(meant)
        self.tilt = believed + meant * self.dt
        self.tilts.append(self.tilt.copy())
        rate = self.gain * meant + self.err
        self.intended_rate = rate
        if self.perturb is not None:
            chol, noise = self.perturb
            rate = rate + chol @ noise.standard_normal(2)
        return rate

    def _moved(self, state: np.ndarray) -> bool:
        """Whether the rules moved the marble since the last step (a fall or a stall)."""
        last, self.last_state = self.last_state, state.copy()
        return last is not None and float(np.linalg.norm(
            state[0:2] - last[0:2] - last[2:4] * self.dt)) > 1.0

    def _restart(self, noisy: np.ndarray) -> None:
        """After the marble was moved, the intermittent hand starts afresh, as a person who
        watched the fall does: it sees the marble where it was put down and the board as it
        is, holds still for its reaction delay, then decides (a choice made before the fall
        would otherwise be held on a level board's marble)."""
        self.seen.clear()
        self.seen.extend([noisy] * self.delay)
        self.tilts.clear()
        self.meant.clear()
        self.tilt = noisy[4:6].copy()
        self.move_t, self.move_s = 0.0, 0.0
        self.next_decision = self.delay * self.dt

    def _submovement(self, want_tilt: np.ndarray, believed: np.ndarray) -> np.ndarray:
        """The intermittent hand's rate this step: at a decision, one minimum-jerk movement from
        the believed tilt to the wanted one (missed by aim_error x its size), then a hold."""
        p, u = self.p, self.rng.uniform
        self.next_decision -= self.dt
        if self.next_decision <= 0.0:
            move = want_tilt - believed
            move = move + self.rng.normal(0.0, 1.0, 2) * p.aim_error * np.abs(move)
            # A minimum-jerk movement's peak speed is 1.875 x size / duration.
            self.move_s = max(u(*p.submovement_s),
                              1.875 * float(np.abs(move).max()) / self.rate)
            self.move, self.move_t = move, 0.0
            self.next_decision += max(self.hold_s, self.move_s)
            self.hold_s = u(*p.decision_s)
        if self.move_t >= self.move_s:
            return np.zeros(2)
        s = (self.move_t + 0.5 * self.dt) / self.move_s
        self.move_t += self.dt
        return self.move * 30.0 * s * s * (1.0 - s) ** 2 / self.move_s

    def set_perturbation(self, cov: np.ndarray, rng: np.random.Generator) -> None:
        """DART (Laskey et al. 2017): from now on white Gaussian noise of covariance *cov*
        (2 x 2, (rad/s)^2) drawn from *rng* is added to the executed rate; the teacher does
        not know it (it sees the board move and corrects), and ``intended_rate`` keeps the
        rate its hand gave."""
        w, v = np.linalg.eigh(np.asarray(cov, dtype=float))
        self.perturb = (v @ np.diag(np.sqrt(np.maximum(w, 0.0))), rng)  # none for cov 0

    def intended(self, state: np.ndarray) -> np.ndarray:
        """The rate the teacher would command at *state*, seen at once and exactly (no delay,
        eye noise or hand error): its law's wanted tilt, reached by its hand's servo, at most
        its hand speed. DAgger's label for a state another player's game visits: call it at
        every step of that game (it follows the route as the marble goes)."""
        return np.clip((self.wanted(state) - state[4:6]) / self.lag, -self.rate, self.rate)

    def wanted(self, state: np.ndarray) -> np.ndarray:
        """The tilt the teacher wants at *state*, seen at once and exactly: DAgger's label for
        a policy that gives the tilt to hold (as :meth:`intended`, call it at every step)."""
        return self._want_tilt(state[0:2], state[2:4], state[2:4], self.kv)

    def _want_tilt(self, pos: np.ndarray, vel: np.ndarray, seen_vel: np.ndarray,
                   kv: float) -> np.ndarray:
        """The tilt the teacher wants for the marble it believes at *pos*, *vel* (its route's
        law, speed errors corrected at *kv* 1/s; *seen_vel*: the velocity its eye last saw,
        for a corner's wait), moving on along the route as it goes."""
        p = self.p
        self._advance_leg(pos)
        wp = self.route[self.leg]
        nxt = self.route[self.leg + 1] if self.leg + 1 < len(self.route) else None
        to_wp = wp.at - pos
        dist = float(np.linalg.norm(to_wp))
        g_eff = ROLLING * G_CM_S2

        if wp.mode == "corner":
            # Roll into the corner, arrive slowly, then hold still with a slight tilt into it.
            speed = min(self.wall_pace, np.sqrt(2 * p.brake_cm_s2 * max(dist - 0.3, 0.0)))
            want_v = speed * to_wp / max(dist, 1e-9)
            acc = kv * (want_v - vel) + 0.5 * g_eff * np.sin(p.press_rad) * wp.press
            still = np.linalg.norm(seen_vel) < p.settle_speed_cm_s and dist < p.capture_cm
            self.settled = self.settled + self.dt if still else 0.0
            if self.settled >= p.settle_s:
                self._next_leg(pos)
        else:
            leg = wp.at - self.leg_start
            leg_len = float(np.linalg.norm(leg))
            along = leg / leg_len if leg_len > 1e-9 else to_wp / max(dist, 1e-9)
            end_speed = self._end_speed(wp, nxt, along)
            cruise = self.wall_pace if wp.mode == "wall" else self.pace
            remaining = float(to_wp @ along)
            speed = min(cruise, np.sqrt(end_speed**2 + 2 * p.brake_cm_s2 * max(remaining, 0.0)))
            # Pull back toward the straight line from the leg's start to the waypoint.
            foot = self.leg_start + along * float((pos - self.leg_start) @ along)
            want_v = speed * along + p.cross_gain * (foot - pos)
            n = self._wall_normal(pos, along) if wp.mode == "wall" else None
            if n is not None:
                # On the wall: hold it with a constant tilt into it, control speed along it.
                t = along - (along @ n) * n
                t /= max(np.linalg.norm(t), 1e-9)
                want_v = speed * t
                v_t = (vel @ t) * t
                acc = kv * (want_v - v_t) + g_eff * np.sin(p.press_rad) * n
            else:
                acc = kv * (want_v - vel)
            lateral = float(np.linalg.norm(to_wp - remaining * along))
            if dist < p.capture_cm or (remaining < 0.5 * p.capture_cm and lateral < 1.5):
                self._next_leg(pos)

        return np.arcsin(np.clip(acc / g_eff, -np.sin(p.max_tilt_rad), np.sin(p.max_tilt_rad)))

    def _wall_normal(self, pos: np.ndarray, along: np.ndarray) -> np.ndarray | None:
        """Unit vector toward the wall to roll along: of the walls within reach, the one most
        parallel to the direction of travel (in a corner both walls are in reach). None if no
        suitable wall is in reach."""
        d, pts = self.games.board.wall_surfaces(pos[None])
        near = d[0] < self.reach_cm
        if not near.any():
            return None
        vec = pts[0, near] - pos
        n = vec / np.maximum(np.linalg.norm(vec, axis=1), 1e-9)[:, None]
        best = int(np.argmin(np.abs(n @ along)))
        # A wall ahead or behind (an end cap, the far side of a corner) is not one to roll along.
        return n[best] if abs(n[best] @ along) < 0.6 else None

    def _end_speed(self, wp: Waypoint, nxt: Waypoint | None, along: np.ndarray) -> float:
        """Speed wanted when passing a waypoint: slower for sharper turns, zero into corners."""
        if nxt is None:
            return self.pace
        if nxt.mode == "corner":
            return 0.0
        out = nxt.at - wp.at
        n = np.linalg.norm(out)
        if n < 1e-9:
            return 0.0
        cos_turn = float(along @ out / n)
        return self.pace * max(0.15, 0.5 * (1 + cos_turn)) ** 1.5

    def _next_leg(self, pos: np.ndarray) -> None:
        if self.leg < len(self.route) - 1:
            self.leg += 1
            self.leg_start = pos.copy()
            self.settled = 0.0


def _in_disc(rng: np.random.Generator, radius: float) -> np.ndarray:
    """A uniform point in a disc of *radius* around 0."""
    angle, r = rng.uniform(0, 2 * np.pi), radius * np.sqrt(rng.uniform())
    return r * np.array([np.cos(angle), np.sin(angle)])


def play_game(board: Board, params: TeacherParams, rng: np.random.Generator,
              games: MazeGames | None = None, max_steps: int | None = None,
              teacher_class: type[Teacher] | None = None,
              perturb: tuple[np.ndarray, np.random.Generator] | None = None) -> dict:
    """Play one teacher game; returns per-step arrays and the summary (time_s, falls).
    *teacher_class*: a subclass of :class:`Teacher` to play (diagnostics that log its plan);
    *perturb*: (covariance, generator) of DART's noise on the executed rates
    (:meth:`Teacher.set_perturbation`). ``intended`` holds the rates the hand gave per step
    (the executed ones, in ``steps``, differ by that noise and the physics' limits)."""
    games = games or MazeGames(board, 1)
    games.reset()
    if params.start_noise_cm > 0:
        games.physics.set_lanes(np.arange(1), board.start + _in_disc(rng, params.start_noise_cm))
    teacher = (teacher_class or Teacher)(games, params, rng)
    if perturb is not None:
        teacher.set_perturbation(*perturb)
    max_steps = max_steps or int(games.rules.max_game_s / games.dt) + 1
    rows, intended = [], []
    for _ in range(max_steps):
        s = games.state()[0]
        rate = teacher.act(s)
        res = games.step(rate[None])
        rows.append(np.concatenate([[games.t_s[0] - games.dt], s, res.applied_rates[0],
                                    [float(res.contact[0])]]))
        intended.append(teacher.intended_rate)
        if res.done[0]:
            break
    arr = np.asarray(rows)
    return {"steps": arr, "intended": np.asarray(intended), "time_s": float(games.game_time_s[0]),
            "falls": int(games.falls[0]), "stalls": int(games.stalls[0]),
            "finished": bool(games.board.in_goal(games.physics.pos)[0])}
