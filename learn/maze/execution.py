"""Executing behavioural primitives (paper A, Sec. 2.3): the constants and interfaces.

An agent repeatedly (1) selects a primitive type and a subgoal for the current state from the memory
of observed instances (:mod:`learn.maze.memory`), (2) checks the state relative to the subgoal
against a primitive-specific range (outside it the invocation fails and the action is zero tilt
velocity), (3) acts with the learned policy of that type on the relative state (state with the
subgoal position subtracted), or with the default policy where the policy has no nearby data, and
(4) ends the primitive when the marble is within half a marble radius of the subgoal, would reach it
on the next step, falls into a hole, leaves a bounding box around start and subgoal, makes or loses
wall contact, or after 4 s. The agent's step is :mod:`learn.maze.agent`; this module holds its
constants and the interface a policy offers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydantic import Field

from common.params import Params

PRIMITIVES = ("roll_to_corner", "corner", "roll_off_wall", "roll_from_wall", "guide")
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
    # Ours: the wall held is one whose surface is within this distance of the marble's (half
    # a marble radius), contact inferred or not: inferred contact ends as soon as the marble
    # moves off the wall, and a hold that needs it never brings the marble back.
    hold_reach_cm: float = Field(0.3, ge=0)

    def kernel(self) -> Execution:
        """These constants as the agent's kernels read them."""
        return Execution(
            max_duration_s=self.max_duration_s,
            arrive_cm=self.arrive_fraction * self.marble_radius_cm,
            bbox_margin_cm=self.bbox_margin_cm, start_range_scale=self.start_range_scale,
            default_speed_cm_s=self.default_speed_cm_s,
            default_rate_rad_s=self.default_rate_rad_s, stuck_s=self.stuck_s,
            min_activation=self.min_activation, wall_hold=self.wall_hold,
            hold_lag_s=self.hold_lag_s, hold_reach_cm=self.hold_reach_cm)


class Execution(NamedTuple):
    """``ExecutionParams`` for the agent's kernels (``learn.maze.agent``), named as there."""

    max_duration_s: float
    arrive_cm: float  # arrive_fraction x marble_radius_cm
    bbox_margin_cm: float
    start_range_scale: float
    default_speed_cm_s: float
    default_rate_rad_s: float
    stuck_s: float
    min_activation: float
    wall_hold: bool
    hold_lag_s: float
    hold_reach_cm: float


class Policy:
    """The interface a per-primitive action policy offers (LWPR, or any stand-in)."""

    def predict_with_activation(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions (n, 2) for relative states X (n, 6) and how much nearby data backs each."""
        raise NotImplementedError


def relative_state(states: np.ndarray, subgoals: np.ndarray, velocity: bool = False
                   ) -> np.ndarray:
    """The paper's policy input: the subgoal position subtracted from the state's position
    (with *velocity*, the subgoal's velocity from the state's velocity too, as
    ``learn.maze.agent.policy_input`` does for a policy with ``rel_vel``)."""
    rel = np.array(states, dtype=float, copy=True)
    rel[:, 0:2] -= subgoals[:, 0:2]
    if velocity:
        rel[:, 2:4] -= subgoals[:, 2:4]
    return rel
