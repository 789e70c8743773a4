"""Wall contact inferred from observed states and the walls' geometry (paper A, section 2.1).

The simulator's contact flag is never read (only ``segmentation.score_contact`` scores against
it). Contact during a control step is inferred from geometry (the marble's surface within a
tolerance of a wall's surface) and from violations of the free-rolling dynamic model (the wall
holds the marble, so the acceleration the tilt asks for into the wall is missing, or an impact
changes the velocity suddenly), kept by hysteresis while the wall stays near.

One rule, in two forms side by side:

- offline, vectorised over a whole game (:func:`analyse_contact`, :func:`infer_contact`), for
  rectangle walls too, returning the gaps and normals segmentation needs;
- online, one step at a time for an agent acting (:func:`online_contact`, numba, capsule walls),
  with the per-wall state carried between steps.

``tests/conformance/test_agent.py`` holds them to the same contact on every step of teacher games.
:func:`wall_surface` and :func:`wall_normal` are the geometry the agent's kernels share.

Conventions. Row ``k`` of a game is the state before control step ``k``; row ``k + 1`` is the
state after it, and the tilt in row ``k + 1`` is the tilt applied during step ``k``. The inferred
contact flag ``k`` means "the marble touched a wall during step k" (the same convention as the
simulator's ``contact`` column).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from numba import njit

from common import jit_cache  # noqa: F401  (before any cached function: see jit_cache)

G_CM_S2 = 981.0
ROLL_ACC_CM_S2 = (5.0 / 7.0) * G_CM_S2  # solid sphere rolling without slipping


class MarbleSpec(Protocol):
    """The board spec's one number contact inference reads."""

    marble_radius_cm: float


class WallGeometry(Protocol):
    """The wall geometry contact inference and segmentation read (a :class:`sim.maze.board.Board`
    is one)."""

    spec: MarbleSpec  # only ``marble_radius_cm`` is read
    capsules: np.ndarray  # (C, 5) x0, y0, x1, y1, radius of every capsule wall, frame included
    rects: np.ndarray  # (R, 4) x_min, y_min, x_max, y_max of rectangular walls

    def wall_surfaces(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed distance (P, W) to each wall surface (capsules, then rects) and the nearest
        points (P, W, 2), for points p (P, 2)."""
        ...


@dataclass(frozen=True)
class ContactThresholds:
    """Thresholds of contact inference (defaults tuned on teacher games 0-9).

    - ``near_tol_cm`` (0.05): geometric gate. A wall is *near* during a step when the marble's
      surface is within this distance of the wall's surface before or after the step. Contact is
      only ever inferred with a near wall. (0.05 cm is well below the marble radius 0.6 cm.)
    - ``res_tol_cm_s2`` (2.0): dynamic-model violation. Measured acceleration (finite difference
      of the velocity over the step) minus the free-rolling model (5/7) g (sin(tilt) - mu_rr
      cos(tilt) sign(v)) is projected on the direction toward each near wall. A residual below
      ``-res_tol`` (the wall pushes back: acceleration into the wall missing while tilted toward
      it, or an impact stopping the normal velocity) starts contact. 2 cm/s^2 is the acceleration
      of a 0.003 rad tilt; free rolling residuals are ~0.
    - ``mu_rr`` (0.0012): rolling resistance in the model (its 0.84 cm/s^2 is below res_tol, so
      a wrong value does little harm).
    - ``sep_speed_cm_s`` (0.1): contact, once started, persists while the wall stays near and the
      marble does not move away from it faster than this (a held marble on a level board shows
      no dynamic evidence, so contact is kept by hysteresis).
    - ``jump_cm`` (0.5): a position change this far from velocity * dt is a teleport (a marble
      moved after a fall); no evidence and no hysteresis across it.
    """

    near_tol_cm: float = 0.05
    res_tol_cm_s2: float = 2.0
    mu_rr: float = 0.0012
    sep_speed_cm_s: float = 0.1
    jump_cm: float = 0.5


DEFAULT_THRESHOLDS = ContactThresholds()


# --- offline: a whole game at once ----------------------------------------------------------
@dataclass(frozen=True)
class ContactAnalysis:
    """Per-step, per-wall quantities behind :func:`infer_contact` (W walls, board order)."""

    contact_w: np.ndarray  # (n, W) bool: inferred contact with wall w during step k
    gap_w: np.ndarray  # (n, W) marble surface to wall w surface after step k (cm)
    near_w: np.ndarray  # (n, W) bool: wall w within near_tol during step k
    normal_w: np.ndarray  # (n, W, 2) unit vector from the marble toward wall w (after step k)
    foot_w: np.ndarray  # (n, W, 2) nearest point of wall w's surface (after step k)
    jump: np.ndarray  # (n,) bool: step k is a teleport

    @property
    def contact(self) -> np.ndarray:
        return self.contact_w.any(axis=1)


def as_states(states: np.ndarray) -> np.ndarray:
    s = np.asarray(states, dtype=float)
    if s.ndim != 2 or s.shape[1] != 6:
        raise ValueError(f"states must be (n, 6) x, y, vx, vy, bx, by; got {s.shape}")
    return s


def analyse_contact(states: np.ndarray, dt: float, geometry: WallGeometry,
                    params: ContactThresholds = DEFAULT_THRESHOLDS) -> ContactAnalysis:
    """Geometry gate + dynamic-model violations + hysteresis, per wall (see
    :class:`ContactThresholds`)."""
    s = as_states(states)
    p = params
    n = len(s)
    pos, vel, tilt = s[:, 0:2], s[:, 2:4], s[:, 4:6]
    d, pts = geometry.wall_surfaces(pos)  # (n, W), (n, W, 2)
    gap = d - geometry.spec.marble_radius_cm
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    near = np.minimum(gap, gap[nxt]) < p.near_tol_cm
    foot = pts[nxt]
    vec = foot - pos[nxt][:, None, :]
    normal = vec / np.maximum(np.linalg.norm(vec, axis=-1, keepdims=True), 1e-12)
    if n < 2:
        empty = np.zeros_like(near)
        return ContactAnalysis(empty, gap[nxt], near, normal, foot, np.zeros(n, bool))

    acc = np.zeros((n, 2))
    acc[:-1] = (vel[1:] - vel[:-1]) / dt
    t_next = tilt[nxt]
    model = ROLL_ACC_CM_S2 * (np.sin(t_next) - p.mu_rr * np.cos(t_next) * np.sign(vel))
    res = acc - model
    res[-1] = 0.0  # no next state: no evidence
    jump = np.zeros(n, bool)
    jump[:-1] = np.linalg.norm(pos[1:] - pos[:-1] - vel[1:] * dt, axis=1) > p.jump_cm
    res_n = np.einsum("nk,nwk->nw", res, normal)
    v_n = np.einsum("nk,nwk->nw", vel[nxt], normal)  # velocity toward the wall after the step
    evidence = near & (res_n < -p.res_tol_cm_s2) & ~jump[:, None]
    keep = near & (v_n > -p.sep_speed_cm_s) & ~jump[:, None]
    contact = np.zeros_like(near)
    prev = np.zeros(near.shape[1], bool)
    for k in range(n):  # hysteresis: started by evidence, kept while near and not separating
        prev = evidence[k] | (prev & keep[k])
        contact[k] = prev
    return ContactAnalysis(contact, gap[nxt], near, normal, foot, jump)


def infer_contact(states: np.ndarray, dt: float, geometry: WallGeometry,
                  params: ContactThresholds = DEFAULT_THRESHOLDS) -> np.ndarray:
    """(n,) bool: did the marble touch a wall during each step, inferred from states only.

    ``states`` (n, 6) x, y, vx, vy, bx, by. Geometry gate (``near_tol_cm``), dynamic-model
    violation (``res_tol_cm_s2``) starting contact, hysteresis (``sep_speed_cm_s``) keeping it;
    see :class:`ContactThresholds` for the defaults.
    """
    return analyse_contact(states, dt, geometry, params).contact


# --- online: one step at a time, for the agent ----------------------------------------------
@njit(cache=True, inline="always")
def wall_surface(caps: np.ndarray, w: int, x: float, y: float) -> tuple[float, float, float]:
    """``Board.wall_surfaces`` for one point and one capsule: (signed distance to the
    surface, nearest surface point x, y)."""
    ax, ay, bx, by, r = caps[w, 0], caps[w, 1], caps[w, 2], caps[w, 3], caps[w, 4]
    abx, aby = bx - ax, by - ay
    t = ((x - ax) * abx + (y - ay) * aby) / (abx * abx + aby * aby)
    t = min(max(t, 0.0), 1.0)
    fx, fy = ax + t * abx, ay + t * aby
    vx, vy = x - fx, y - fy
    dist = np.sqrt(vx * vx + vy * vy)
    inv = 1.0 / max(dist, 1e-12)
    return dist - r, fx - vx * inv * -r, fy - vy * inv * -r


class ContactParams(NamedTuple):
    """``ContactThresholds`` for the online kernel, the marble radius and the control period."""

    near_tol_cm: float
    res_tol_cm_s2: float
    mu_rr: float
    sep_speed_cm_s: float
    jump_cm: float
    marble_radius_cm: float
    dt: float


def contact_params(marble_radius_cm: float, dt: float,
                   sp: ContactThresholds = DEFAULT_THRESHOLDS) -> ContactParams:
    """The thresholds ``sp`` (by default the offline inference's) for the online kernel."""
    return ContactParams(near_tol_cm=sp.near_tol_cm, res_tol_cm_s2=sp.res_tol_cm_s2,
                         mu_rr=sp.mu_rr, sep_speed_cm_s=sp.sep_speed_cm_s, jump_cm=sp.jump_cm,
                         marble_radius_cm=float(marble_radius_cm), dt=float(dt))


@njit(cache=True)
def online_contact(caps: np.ndarray, prev: np.ndarray, now: np.ndarray, walls: np.ndarray,
                   p: ContactParams) -> bool:
    """Contact during the step from state prev to state now; ``walls`` (W,) bool is the lane's
    per-wall contact state, updated in place (the oracle: ``OnlineContact.__call__``)."""
    ax = (now[2] - prev[2]) / p.dt
    ay = (now[3] - prev[3]) / p.dt
    mx = ROLL_ACC_CM_S2 * (np.sin(now[4]) - p.mu_rr * np.cos(now[4]) * np.sign(prev[2]))
    my = ROLL_ACC_CM_S2 * (np.sin(now[5]) - p.mu_rr * np.cos(now[5]) * np.sign(prev[3]))
    jx = now[0] - prev[0] - now[2] * p.dt
    jy = now[1] - prev[1] - now[3] * p.dt
    jump = np.sqrt(jx * jx + jy * jy) > p.jump_cm
    anyc = False
    for w in range(caps.shape[0]):
        d0, _, _ = wall_surface(caps, w, prev[0], prev[1])
        d1, fx, fy = wall_surface(caps, w, now[0], now[1])
        near = min(d0, d1) - p.marble_radius_cm < p.near_tol_cm
        nx, ny = fx - now[0], fy - now[1]
        inv = 1.0 / max(np.sqrt(nx * nx + ny * ny), 1e-12)
        nx, ny = nx * inv, ny * inv
        res_n = (ax - mx) * nx + (ay - my) * ny
        v_n = now[2] * nx + now[3] * ny
        evidence = near and res_n < -p.res_tol_cm_s2 and not jump
        keep = near and v_n > -p.sep_speed_cm_s and not jump
        walls[w] = evidence or (walls[w] and keep)
        anyc = anyc or walls[w]
    return anyc


@njit(cache=True)
def wall_normal(caps: np.ndarray, x: float, y: float) -> tuple[float, float]:
    """Unit vector from (x, y) toward the nearest wall surface."""
    best, bx, by = np.inf, x, y
    for w in range(caps.shape[0]):
        d, fx, fy = wall_surface(caps, w, x, y)
        if d < best:
            best, bx, by = d, fx, fy
    vx, vy = bx - x, by - y
    inv = 1.0 / max(np.sqrt(vx * vx + vy * vy), 1e-12)
    return vx * inv, vy * inv
