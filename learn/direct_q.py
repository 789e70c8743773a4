"""DIRECT (paper A's direct state-to-action baseline): its constants, grid and demo actions.

Sutton & Barto sec. 6.5 Q-learning on a grid over the 6-D maze state: marble position in 1 cm
cells, velocity in 10 cm/s cells over +-50 cm/s, board angles in 0.01 rad cells over +-0.14 rad
(52,684,800 states, 9 actions: each board angle changes by -0.01, 0 or +0.01 rad per step).
Softmax action choice p(a) ~ exp((Q(a) - Q_init) / t), counter-based uniforms, one sparse table
per trial. The learner itself is written once, as numba kernels in ``learn.direct_q_jit``, which
both physics engines' loops call; its numpy reference is ``tests/oracles/direct_q_numpy.py``.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from common.params import Params


class DirectQParams(Params):
    """The paper's constants for the DIRECT learner (paper A's direct mapping baseline)."""

    position_cell_cm: float = Field(1.0, gt=0)
    velocity_cell_cm_s: float = Field(10.0, gt=0)
    velocity_max_cm_s: float = Field(50.0, gt=0)
    angle_cell_rad: float = Field(0.01, gt=0)
    angle_max_rad: float = Field(0.14, gt=0)
    angle_step_rad: float = Field(0.01, gt=0)  # change of each board angle per action
    step_size: float = Field(0.2, gt=0, le=1)
    discount: float = Field(0.999, ge=0, le=1)
    q_init: float = -500.0
    temperature: float = Field(10.0, gt=0)


class StateGrid:
    """Discretisation of (mx, my, vx, vy, bx, by) into one integer per state: the constants
    (``direct_q_jit.state_key`` maps a state to its index)."""

    def __init__(self, board_size_cm: tuple[float, float], p: DirectQParams):
        w, h = board_size_cm
        self.lo = np.array([0.0, 0.0, -p.velocity_max_cm_s, -p.velocity_max_cm_s,
                            -p.angle_max_rad, -p.angle_max_rad])
        self.cell = np.array([p.position_cell_cm, p.position_cell_cm, p.velocity_cell_cm_s,
                              p.velocity_cell_cm_s, p.angle_cell_rad, p.angle_cell_rad])
        self.n = np.array([np.ceil(w / p.position_cell_cm), np.ceil(h / p.position_cell_cm),
                           round(2 * p.velocity_max_cm_s / p.velocity_cell_cm_s),
                           round(2 * p.velocity_max_cm_s / p.velocity_cell_cm_s),
                           round(2 * p.angle_max_rad / p.angle_cell_rad),
                           round(2 * p.angle_max_rad / p.angle_cell_rad)], dtype=np.int64)
        self.n_states = int(np.prod(self.n))
        # Mixed-radix strides: index = sum_j cell_j * stride_j.
        self.stride = np.concatenate([np.cumprod(self.n[::-1])[::-1][1:], [1]]).astype(np.int64)
        self.inv_cell = 1.0 / self.cell
        self.top = self.n - 1


def action_deltas(p: DirectQParams) -> np.ndarray:
    """(9, 2) board-angle changes per step of the 9 joint actions (row = 3 * ix + iy)."""
    steps = np.array([-1.0, 0.0, 1.0]) * p.angle_step_rad
    return np.stack(np.meshgrid(steps, steps, indexing="ij"), -1).reshape(9, 2)


def replay_actions(tilts_rad: np.ndarray, p: DirectQParams) -> np.ndarray:
    """The 9-action sequence that follows an observed tilt path (n + 1, 2), one action per step
    (teacher demos). A teacher turns the board by far less than one step per 60 Hz step, so
    mapping each step's change to the nearest action on its own rounds 96-98% of them to "no
    change" and a replay would teach "never tilt". Instead, per axis the board the actions would
    have turned is kept, and a step of
    ``angle_step_rad`` is taken whenever the observed tilt has moved a whole step away from it,
    so the replayed board stays within one step of the teacher's."""
    held = tilts_rad[0].astype(float).copy()
    k = np.ones((len(tilts_rad) - 1, 2), dtype=np.int64)  # 1: no change
    for i, tilt in enumerate(tilts_rad[1:]):
        for j in range(2):
            if tilt[j] - held[j] >= p.angle_step_rad:
                k[i, j], held[j] = 2, held[j] + p.angle_step_rad
            elif held[j] - tilt[j] >= p.angle_step_rad:
                k[i, j], held[j] = 0, held[j] - p.angle_step_rad
    return 3 * k[:, 0] + k[:, 1]
