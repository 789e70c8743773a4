"""Executing behavioural primitives (paper A, Sec. 2.3), vectorised across lanes.

An agent repeatedly (1) selects a primitive type and a subgoal for the current state from the
memory of observed instances (:mod:`learn.memory`), (2) checks the state relative to the subgoal
against a primitive-specific range (outside it the invocation fails and the action is zero tilt
velocity), (3) acts with the learned policy of that type on the relative state (state with the
subgoal position subtracted), or with the default policy where the policy has no nearby data,
and (4) ends the primitive when the marble is within half a marble radius of the subgoal, would
reach it on the next step, falls into a hole, leaves a bounding box around start and subgoal,
makes or loses wall contact, or after 4 s. No pymunk: the caller steps the world.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from common.params import Params
from learn.memory import Neighbours, PrimitiveMemory

PRIMITIVES = ("roll_to_corner", "corner", "roll_off_wall", "roll_from_wall", "guide")
_INDEX = {name: k for k, name in enumerate(PRIMITIVES)}
# Primitives that roll along a wall: only motion along it is learned, the tilt into it is held.
WALL_KINDS = ("roll_to_corner", "roll_off_wall")


class ExecutionParams(Params):
    """Termination and fallback constants (paper's where given, ours documented otherwise)."""

    max_duration_s: float = Field(4.0, gt=0)  # paper: primitives end after 4 s
    arrive_fraction: float = Field(0.5, gt=0)  # paper: within half a marble radius
    marble_radius_cm: float = Field(0.6, gt=0)
    bbox_margin_cm: float = Field(1.0, ge=0)  # ours: slack around the start-subgoal box
    start_range_scale: float = Field(1.5, gt=0)  # ours: x the largest start-subgoal distance seen
    default_speed_cm_s: float = Field(1.0, gt=0)  # paper: default policy accelerates below this
    default_rate_rad_s: float = Field(0.3, gt=0)  # ours: "tilt slightly" = this rate
    # Ours: a marble slower than default_speed_cm_s for this long also gets the default
    # policy (0 disables), since a learned policy may hold a resting marble still forever.
    stuck_s: float = Field(0.5, ge=0)
    # Ours: the policy is used where its activation exceeds this (the paper: "non-zero"; far
    # from data LWPR's local linear models extrapolate badly).
    min_activation: float = Field(0.1, ge=0)
    wall_hold: bool = True  # paper: wall rolling holds a constant tilt toward the wall
    hold_lag_s: float = Field(0.1, gt=0)  # ours: how fast the held tilt is restored


class Policy:
    """The interface a per-primitive action policy offers (LWPR, or any stand-in)."""

    def predict_with_activation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions (n, 2) for relative states X (n, 6) and how much nearby data backs each."""
        raise NotImplementedError


def relative_state(states: np.ndarray, subgoals: np.ndarray) -> np.ndarray:
    """The paper's policy input: the subgoal position subtracted from the state's position."""
    rel = np.array(states, dtype=float, copy=True)
    rel[:, 0:2] -= subgoals[:, 0:2]
    return rel


class SelectionObserver:
    """What learning from practice needs to see of the agent (:mod:`learn.practice`)."""

    def selected(self, lanes: np.ndarray, states: np.ndarray, neighbours: Neighbours,
                 timed_out: np.ndarray) -> None:
        """New primitives were chosen for *lanes* at *states* from *neighbours*; ``timed_out``
        says whether each lane's previous primitive was ended by the 4 s rule."""
        raise NotImplementedError


@dataclass
class LaneState:
    """What each lane is executing."""

    kind: np.ndarray  # (L,) index into PRIMITIVES, -1 = none
    subgoal: np.ndarray  # (L, 6)
    start_pos: np.ndarray  # (L, 2)
    elapsed_s: np.ndarray  # (L,)
    contact: np.ndarray  # (L,) wall contact when the primitive started (inferred)
    contact_known: np.ndarray  # (L,) False until contact could be inferred (needs a prior state)

    @classmethod
    def empty(cls, n: int) -> LaneState:
        return cls(np.full(n, -1), np.zeros((n, 6)), np.zeros((n, 2)), np.zeros(n),
                   np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))


class PrimitiveAgent:
    """Plays with primitives: selection + subgoal from memory, per-type policies, termination.

    ``policies`` maps primitive names to :class:`Policy`; ``start_range`` the largest
    start-to-subgoal distance (cm) observed per primitive; ``contact_fn(prev, now, lanes)``
    infers wall contact from observed states (the learner never sees pymunk's).
    """

    def __init__(self, memory: PrimitiveMemory, policies: dict[str, Policy],
                 start_range: dict[str, float], n_lanes: int, dt: float,
                 contact_fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
                 params: ExecutionParams | None = None,
                 wall_normal: Callable[[np.ndarray], np.ndarray] | None = None,
                 press_tilt: dict[str, float] | None = None,
                 observer: SelectionObserver | None = None):
        self.memory, self.policies, self.dt = memory, policies, dt
        self.observer = observer
        self.wall_normal = wall_normal  # positions (k, 2) -> unit vectors toward nearest wall
        self.press = np.array([(press_tilt or {}).get(k, 0.0) for k in PRIMITIVES])
        self.p = params or ExecutionParams()
        self.range = np.array([start_range.get(k, 0.0) for k in PRIMITIVES])
        self.contact_fn = contact_fn
        self.lanes = LaneState.empty(n_lanes)
        self.prev: np.ndarray | None = None
        self.timed_out = np.zeros(n_lanes, dtype=bool)  # last primitive ended by the 4 s rule
        self.slow_s = np.zeros(n_lanes)  # how long each marble has been slower than default

    def reset(self, lanes: np.ndarray) -> None:
        """Forget what the given lanes were doing (a new game, a teleport)."""
        self.lanes.kind[lanes] = -1
        self.slow_s[lanes] = 0.0
        if self.prev is not None:
            self.prev[lanes] = np.nan

    def start(self, lanes: np.ndarray, kind: str, subgoals: np.ndarray,
              states: np.ndarray) -> None:
        """Invoke primitive *kind* with given subgoals on lanes (bypassing selection)."""
        L = self.lanes
        L.kind[lanes] = _INDEX[kind]
        L.subgoal[lanes] = subgoals
        L.start_pos[lanes] = states[:, 0:2]
        L.elapsed_s[lanes] = 0.0
        L.contact[lanes] = False
        L.contact_known[lanes] = False  # learnt from the first inferred step

    def act(self, states: np.ndarray, select: bool = True) -> np.ndarray:
        """Tilt rates (L, 2) for the current observed states (L, 6).

        With ``select=False`` lanes whose primitive ended get no new one (zero rates), so a
        single primitive can be run and measured.
        """
        L, p = self.lanes, self.p
        contact = self._contact(states)
        self._terminate(states, contact)
        need = np.flatnonzero(L.kind < 0) if select else np.zeros(0, dtype=int)
        if len(need):
            names, theta, nb = self.memory.subgoal(states[need])
            if self.observer is not None:
                self.observer.selected(need, states[need], nb, self.timed_out[need])
            self.timed_out[need] = False
            L.kind[need] = [_INDEX[n] for n in names]
            L.subgoal[need] = theta
            L.start_pos[need] = states[need, 0:2]
            L.elapsed_s[need] = 0.0
            L.contact[need] = contact[need]
            L.contact_known[need] = self._known(need)
        rates = np.zeros((len(states), 2))
        rel = relative_state(states, L.subgoal)
        dist = np.linalg.norm(rel[:, 0:2], axis=1)
        # Start check on invocation: too far from the subgoal for this type -> zero tilt rate.
        fresh = (L.elapsed_s == 0.0) & (L.kind >= 0)
        failed = fresh & (dist > p.start_range_scale * self.range[L.kind])
        slow = np.linalg.norm(states[:, 2:4], axis=1) < p.default_speed_cm_s
        self.slow_s = np.where(slow, self.slow_s + self.dt, 0.0)
        stuck = (self.slow_s > p.stuck_s) if p.stuck_s > 0 else np.zeros(len(slow), bool)
        for k, name in enumerate(PRIMITIVES):
            lanes = np.flatnonzero((L.kind == k) & ~failed)
            if not len(lanes) or name not in self.policies:
                continue
            act, activation = self.policies[name].predict_with_activation(rel[lanes])
            use = (activation > p.min_activation) & ~stuck[lanes]
            rates[lanes[use]] = act[use]
            off = lanes[~use]
            rates[off] = self._default(states[off], L.subgoal[off], slow[off])
        if self.p.wall_hold and self.wall_normal is not None:
            self._hold_wall(states, rates, contact & ~failed)
        L.kind[failed] = -1  # choose again next step
        L.elapsed_s += self.dt
        self.prev = states.copy()
        return rates

    def _hold_wall(self, states: np.ndarray, rates: np.ndarray, contact: np.ndarray) -> None:
        """On wall primitives in contact: keep the learned along-wall rate, replace the rate
        into the wall by one that restores the press tilt observed in the training data."""
        wall = np.isin(self.lanes.kind, [_INDEX[k] for k in WALL_KINDS]) & contact
        lanes = np.flatnonzero(wall)
        if not len(lanes):
            return
        n = self.wall_normal(states[lanes, 0:2])
        tilt = states[lanes, 4:6]
        along = rates[lanes] - (rates[lanes] * n).sum(1, keepdims=True) * n
        press = self.press[self.lanes.kind[lanes]]
        into = (press - (tilt * n).sum(1)) / self.p.hold_lag_s
        rates[lanes] = along + into[:, None] * n

    def _known(self, lanes: np.ndarray) -> np.ndarray:
        """Whether contact can be inferred for lanes (a previous state exists)."""
        if self.prev is None:
            return np.zeros(len(lanes), dtype=bool)
        return ~np.isnan(self.prev[lanes, 0])

    def _contact(self, states: np.ndarray, lanes: np.ndarray | None = None) -> np.ndarray:
        """Inferred contact for the given lanes (all by default) from their previous state."""
        lanes = np.arange(len(self.lanes.kind)) if lanes is None else np.asarray(lanes)
        out = np.zeros(len(lanes), dtype=bool)
        if self.prev is None:
            return out
        known = ~np.isnan(self.prev[lanes, 0])
        out[known] = self.contact_fn(self.prev[lanes[known]], states[known], lanes[known])
        return out

    def _default(self, states: np.ndarray, subgoals: np.ndarray, slow: np.ndarray
                 ) -> np.ndarray:
        """Paper's default policy: tilt slightly toward the subgoal when slower than 1 cm/s
        (``slow``), otherwise leave the tilt unchanged."""
        to_goal = subgoals[:, 0:2] - states[:, 0:2]
        unit = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-9)
        return np.where(slow[:, None], self.p.default_rate_rad_s * unit, 0.0)

    def _terminate(self, states: np.ndarray, contact: np.ndarray) -> None:
        """End primitives by the paper's rules; ended lanes get kind -1 (select again)."""
        L, p = self.lanes, self.p
        running = L.kind >= 0
        if not running.any():
            return
        pos, vel, goal = states[:, 0:2], states[:, 2:4], L.subgoal[:, 0:2]
        near = p.arrive_fraction * p.marble_radius_cm
        arrived = np.linalg.norm(pos - goal, axis=1) < near
        next_gap = np.linalg.norm(pos + vel * self.dt - goal, axis=1)
        reach_next = next_gap < near
        lo = np.minimum(L.start_pos, goal) - p.bbox_margin_cm
        hi = np.maximum(L.start_pos, goal) + p.bbox_margin_cm
        outside = np.any((pos < lo) | (pos > hi), axis=1)
        contact_change = L.contact_known & (contact != L.contact)
        learn = ~L.contact_known & self._known(np.arange(len(L.kind)))
        L.contact[learn], L.contact_known[learn] = contact[learn], True
        timeout = L.elapsed_s >= p.max_duration_s
        end = running & (arrived | reach_next | outside | contact_change | timeout)
        L.kind[end] = -1
        self.timed_out[end] = timeout[end]
