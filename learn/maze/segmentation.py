"""Segmenting observed marble-maze games into behavioural primitives (paper A, section 2.1).

Observed data only: a game is a sequence of 6-D states ``x, y, vx, vy, bx, by`` (cm, cm/s, rad)
sampled every ``dt`` plus, optionally, the actions ``dbx, dby`` (rad/s). Wall contact is inferred
per control step from the states and the walls' geometry (:mod:`learn.maze.contact`). Primitive
instances are then found by searching the sequence of critical events: wall contact starting and
ending, and corners (contact with one wall while touching a second, differently oriented one).
The simulator's ``contact`` column is never read here; only :func:`score_contact` does, to score
the inference.

An :class:`Instance` covers rows ``start..end`` inclusive; its subgoal is the state at ``end``,
which is where the next primitive starts. Stretches that fit no primitive are left as gaps.

Thresholds live in :class:`SegmentParams` (defaults documented there). They were chosen on games
0-9 of ``results/maze-demos/games.csv`` and checked on games 10-49.

Nothing here imports pymunk or the simulator: the geometry is any :class:`WallGeometry` (the
experiments pass a :class:`sim.maze.board.Board`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from .contact import (
    ContactAnalysis,
    ContactThresholds,
    WallGeometry,
    analyse_contact,
    as_states,
    infer_contact,
)

KINDS = ("roll_to_corner", "corner", "roll_off_wall", "roll_from_wall", "guide")
STATE_COLS = ("x_cm", "y_cm", "vx_cm_s", "vy_cm_s", "bx_rad", "by_rad")
ACTION_COLS = ("dbx_rad_s", "dby_rad_s")
# play_game's short column names -> the CSV unit names
_ALIASES = {"t": "t_s", "x": "x_cm", "y": "y_cm", "vx": "vx_cm_s", "vy": "vy_cm_s",
            "bx": "bx_rad", "by": "by_rad", "dbx": "dbx_rad_s", "dby": "dby_rad_s"}
_PLAY_GAME_COLS = ("t", "x", "y", "vx", "vy", "bx", "by", "dbx", "dby", "contact")


@dataclass(frozen=True)
class SegmentParams(ContactThresholds):
    """Thresholds of contact inference (:class:`learn.maze.contact.ContactThresholds`, the first
    fields) and of segmentation (defaults tuned on games 0-9):

    - ``merge_free_steps`` (6): contact runs separated by at most this many free steps (0.1 s at
      60 Hz; bounces) form one contact event; so do runs between which the marble stayed within
      ``hover_cm`` (0.1) of a wall it touched at the end of the first run (it hovered along it).
    - ``corner_dot`` (0.5): two walls form a corner when their inward normals differ by more
      than 60 degrees (dot product below this).
    - ``corner_tol_cm`` (0.6): a corner episode starts when the marble, in contact with one wall,
      is near (``near_tol_cm``) a second wall of a corner (it hits the other wall) and lasts while
      both walls stay within this distance (a marble radius) of the marble's surface.
    - ``end_tol_cm`` (0.6): contact released within this distance (a marble radius) of the end
      of a wall's centre line, or beyond it, is a release off the wall's end (``roll_off_wall``).
    - ``min_roll_steps`` (6): a wall roll (to a corner, off a wall) needs this many contact steps.
    - ``guide_turn_rad`` (1.0): a free stretch is split into guides where the heading has turned
      by more than this since the guide's start.
    - ``guide_max_s`` (2.0) / ``guide_min_s`` (0.25): guide pieces are split at this length and
      pieces shorter than ``guide_min_s`` are merged into the previous one (a free stretch shorter
      than it is a gap).
    - ``heading_speed_cm_s`` (0.5): heading is only measured above this speed.
    """

    merge_free_steps: int = 6
    hover_cm: float = 0.1
    corner_dot: float = 0.5
    corner_tol_cm: float = 0.6
    end_tol_cm: float = 0.6
    min_roll_steps: int = 6
    guide_turn_rad: float = 1.0
    guide_max_s: float = 2.0
    guide_min_s: float = 0.25
    heading_speed_cm_s: float = 0.5


DEFAULT_PARAMS = SegmentParams()


@dataclass(frozen=True, eq=False)
class Instance:
    """One observed primitive instance: rows ``start..end`` (inclusive) of a game.

    ``subgoal`` is the state at ``end`` (the transition to the next primitive); ``states`` (m, 6)
    and ``actions`` (m, 2) are the rows inside it (views of the game's arrays; actions are NaN
    when the game was given without actions).
    """

    kind: str
    game: int
    start: int
    end: int
    start_state: np.ndarray
    subgoal: np.ndarray
    states: np.ndarray = field(repr=False)
    actions: np.ndarray = field(repr=False)

    @property
    def n_steps(self) -> int:
        return self.end - self.start


# --- segmentation ------------------------------------------------------------------------------
def _runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) inclusive index ranges where flag is True."""
    edges = np.diff(np.concatenate([[0], flag.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _merge_events(runs: list[tuple[int, int]], ca: ContactAnalysis, in_corner: np.ndarray,
                  p: SegmentParams) -> list[tuple[int, int]]:
    """Contact runs joined across short free gaps, gaps spent hovering along a touched wall and
    gaps inside a corner episode (the marble crossing the corner from one wall to the other)."""
    out: list[tuple[int, int]] = []
    for a, b in runs:
        if out:
            prev_last = out[-1][1]
            free = slice(prev_last + 1, a)
            walls = ca.contact_w[prev_last]
            short = a - prev_last - 1 <= p.merge_free_steps
            hover = bool((ca.gap_w[free][:, walls].min(axis=1) < p.hover_cm).all())
            corner = bool(in_corner[prev_last:a + 1].all())
            if short or hover or corner:
                out[-1] = (out[-1][0], b)
                continue
        out.append((a, b))
    return out


def _corner_flags(ca: ContactAnalysis, p: SegmentParams) -> tuple[np.ndarray, np.ndarray]:
    """Per step: ``hit`` (in contact with a wall while a second wall of a corner is near) and
    ``zone`` (two walls of a corner both within corner_tol_cm)."""
    n = len(ca.contact)
    hit, zone = np.zeros(n, bool), np.zeros(n, bool)
    close = ca.gap_w < p.corner_tol_cm
    for k in np.flatnonzero(close.sum(1) >= 2):
        nn = ca.normal_w[k]
        cl = np.flatnonzero(close[k])
        zone[k] = bool((nn[cl] @ nn[cl].T < p.corner_dot).any())
        if zone[k] and ca.contact[k]:
            touch, near = np.flatnonzero(ca.contact_w[k]), np.flatnonzero(ca.near_w[k])
            hit[k] = bool((nn[touch] @ nn[near].T < p.corner_dot).any())
    return hit, zone


def _corner_episodes(hit: np.ndarray, zone: np.ndarray) -> list[tuple[int, int]]:
    """(first, stop) corner episodes: from a hit while the corner zone lasts (stop exclusive)."""
    out = []
    k, b = 0, len(hit) - 1
    while k <= b:
        if hit[k]:
            j = k
            while j + 1 <= b and zone[j + 1]:
                j += 1
            out.append((k, j + 1))
            k = j + 1
        else:
            k += 1
    return out


def _wall_end_release(geometry: WallGeometry, ca: ContactAnalysis, states: np.ndarray, last: int,
                      touched: np.ndarray, end_tol: float) -> bool:
    """Did contact end at the end of a wall: the marble rolled off past the wall's end?

    At the last contact step, the wall the marble leaves is the nearest touched one; it is left
    at its end when the marble centre lies beyond, or within ``end_tol`` of, the end of the
    wall's centre line (a capsule end cap; a rectangle: past one of its corners on both axes).
    """
    if not touched.any():
        return False
    w_idx = np.flatnonzero(touched)
    pos = states[min(last + 1, len(states) - 1), 0:2]
    caps = geometry.capsules
    dists = np.linalg.norm(ca.foot_w[last, w_idx] - pos, axis=1)
    w = int(w_idx[np.argmin(dists)])
    if w < len(caps):
        a, b = caps[w, 0:2], caps[w, 2:4]
        ab = b - a
        length = float(np.linalg.norm(ab))
        along = float((pos - a) @ ab) / max(length, 1e-12)
        return not end_tol < along < length - end_tol
    lo, hi = geometry.rects[w - len(caps), 0:2], geometry.rects[w - len(caps), 2:4]
    return bool(np.all((pos < lo + end_tol) | (pos > hi - end_tol)))


def _split_guide(states: np.ndarray, a: int, b: int, dt: float,
                 p: SegmentParams) -> list[tuple[int, int]]:
    """Split the free stretch a..b into guide pieces at turns of the heading and by length."""
    max_steps = max(1, int(round(p.guide_max_s / dt)))
    min_steps = max(1, int(round(p.guide_min_s / dt)))
    vel = states[:, 2:4]
    speed = np.linalg.norm(vel, axis=1)
    cuts = [a]
    ref = None
    for k in range(a + 1, b):
        if speed[k] > p.heading_speed_cm_s:
            h = vel[k] / speed[k]
            if ref is None:
                ref = h
            elif np.arccos(np.clip(h @ ref, -1.0, 1.0)) > p.guide_turn_rad:
                cuts.append(k)
                ref = h
                continue
        if k - cuts[-1] >= max_steps:
            cuts.append(k)
            ref = vel[k] / speed[k] if speed[k] > p.heading_speed_cm_s else None
    cuts.append(b)
    pieces = [(cuts[i], cuts[i + 1]) for i in range(len(cuts) - 1)]
    merged: list[tuple[int, int]] = []
    for lo, hi in pieces:
        if merged and hi - lo < min_steps:
            merged[-1] = (merged[-1][0], hi)
        else:
            merged.append((lo, hi))
    if len(merged) > 1 and merged[0][1] - merged[0][0] < min_steps:
        merged[1] = (merged[0][0], merged[1][1])
        merged.pop(0)
    return [(lo, hi) for lo, hi in merged if hi - lo >= min_steps]


def segment_game(states: np.ndarray, dt: float, geometry: WallGeometry,
                 actions: np.ndarray | None = None, game: int = 0,
                 params: SegmentParams = DEFAULT_PARAMS) -> list[Instance]:
    """Primitive instances of one game, in time order, found from critical events.

    Each contact event (inferred contact runs, bounces merged) is searched for corner episodes
    (contact with one wall while a second, differently oriented wall is near):

    - wall contact before the first corner episode (or between two) -> ``roll_to_corner``
      (contact start .. arrival in the corner);
    - a corner episode -> ``corner`` (arrival .. the marble leaves the corner);
    - contact after the last corner (or a contact event without corner) that ends at a wall's end
      -> ``roll_off_wall``; that ends elsewhere -> ``roll_from_wall`` (a hit or a roll manoeuvred
      off the wall); contact still going on at the game's end fits nothing (a gap);
    - free stretches between contact events -> ``guide`` pieces (split at turns and by length).

    Every instance ends at the row where the next primitive starts; ``subgoal`` is that row.
    """
    s = as_states(states)
    n = len(s)
    p = params
    act = np.full((n, 2), np.nan) if actions is None else np.asarray(actions, dtype=float)
    if act.shape != (n, 2):
        raise ValueError(f"actions must be ({n}, 2); got {act.shape}")
    if n < 2:
        return []
    ca = analyse_contact(s, dt, geometry, p)
    contact = ca.contact
    hit, zone = _corner_flags(ca, p)
    all_episodes = _corner_episodes(hit, zone)
    in_corner = np.zeros(n, bool)
    for c0, c1 in all_episodes:
        in_corner[c0:c1] = True
    events = _merge_events(_runs(contact), ca, in_corner, p)
    spans: list[tuple[str, int, int]] = []

    def add(kind: str, a: int, b: int) -> None:
        if b > a:
            spans.append((kind, a, b))

    free_from = 0
    for first, last in events:
        for ga, gb in _split_guide(s, free_from, first, dt, p):
            add("guide", ga, gb)
        release = last + 1  # first free row after the event
        touched_last = ca.contact_w[last]
        episodes = [(max(c0, first), min(c1, release)) for c0, c1 in all_episodes
                    if c0 <= last and c1 > first]
        cursor = first
        for c0, c1 in episodes:
            if c0 - cursor >= p.min_roll_steps:
                add("roll_to_corner", cursor, c0)
            add("corner", c0 if c0 - cursor >= p.min_roll_steps else cursor, c1)
            cursor = c1
        if release >= n:
            # Contact lasts to the game's end: the final roll along a wall into the goal.
            # It ends at the goal rather than a wall's end; without it no instance would
            # lead into the goal.
            if n - 1 - cursor >= p.min_roll_steps:
                add("roll_off_wall", cursor, n - 1)
            free_from = n - 1
            continue
        rest = release - cursor
        if rest > 0:
            # contact after the last corner (or the whole event): how did it end?
            w_touched = ca.contact_w[cursor:release].any(axis=0) & touched_last
            if not w_touched.any():
                w_touched = ca.contact_w[cursor:release].any(axis=0)
            off_end = _wall_end_release(geometry, ca, s, last, w_touched, p.end_tol_cm)
            if off_end and rest >= p.min_roll_steps:
                add("roll_off_wall", cursor, release)
            elif not episodes or rest >= p.min_roll_steps:
                add("roll_from_wall", cursor, release)
            elif spans and spans[-1][0] == "corner":  # short exit: part of leaving the corner
                kind, a, _ = spans.pop()
                add(kind, a, release)
        free_from = release
    if free_from < n - 1:
        for ga, gb in _split_guide(s, free_from, n - 1, dt, p):
            add("guide", ga, gb)
    return [Instance(kind, game, a, b, s[a].copy(), s[b].copy(), s[a:b + 1], act[a:b + 1])
            for kind, a, b in spans]


def expand_instances(instances: list[Instance], stride: int,
                     include_original: bool = True) -> list[Instance]:
    """Shorter instances from intermediate points (paper Fig 4).

    Every ``stride`` rows after an instance's start (``start + stride, start + 2 stride, ...``,
    strictly before ``end``) starts a shorter instance of the same kind with the same end and
    subgoal. The originals are kept (first, per instance) unless ``include_original`` is False.
    """
    if stride < 1:
        raise ValueError("stride must be >= 1")
    out: list[Instance] = []
    for inst in instances:
        first = inst.start if include_original else inst.start + stride
        for j in range(first, inst.end, stride):
            k = j - inst.start
            out.append(replace(inst, start=j, start_state=inst.states[k].copy(),
                               states=inst.states[k:], actions=inst.actions[k:]))
    return out


# --- data frames -------------------------------------------------------------------------------
def steps_to_frame(steps: np.ndarray, game: int = 0) -> pd.DataFrame:
    """``play_game(...)["steps"]`` (t, x, y, vx, vy, bx, by, dbx, dby, contact) as a frame with
    the CSV column names (``contact`` kept as the ground truth column)."""
    df = pd.DataFrame(np.asarray(steps), columns=list(_PLAY_GAME_COLS)).rename(columns=_ALIASES)
    df.insert(0, "game", game)
    return df


def _normalise(df: pd.DataFrame) -> pd.DataFrame:
    df = df.rename(columns={k: v for k, v in _ALIASES.items() if k in df.columns})
    df = df.reset_index(drop=True)  # row labels are used to pair predictions with the truth
    if "game" not in df.columns:
        df = df.assign(game=0)
    missing = [c for c in STATE_COLS if c not in df.columns]
    if missing:
        raise ValueError(f"games frame lacks columns {missing}")
    return df


def segment_frame(games_df: pd.DataFrame, geometry: WallGeometry, dt: float = 1 / 60,
                  params: SegmentParams = DEFAULT_PARAMS) -> dict[int, list[Instance]]:
    """Instances per game of a frame of games (CSV or play_game column names)."""
    df = _normalise(games_df)
    out: dict[int, list[Instance]] = {}
    for gid, g in df.groupby("game", sort=True):
        states = g[list(STATE_COLS)].to_numpy(dtype=float)
        acts = g[list(ACTION_COLS)].to_numpy(dtype=float) if set(ACTION_COLS) <= set(g) else None
        out[int(gid)] = segment_game(states, dt, geometry, acts, int(gid), params)
    return out


def instances_frame(instances: list[Instance], dt: float = 1 / 60) -> pd.DataFrame:
    """One row per instance: game, kind, start, end, duration_s, start_* and subgoal_*."""
    cols = ["game", "kind", "start", "end", "duration_s"]
    cols += [f"start_{c}" for c in STATE_COLS] + [f"subgoal_{c}" for c in STATE_COLS]
    rows = [[i.game, i.kind, i.start, i.end, (i.end - i.start) * dt, *i.start_state, *i.subgoal]
            for i in instances]
    return pd.DataFrame(rows, columns=cols)


def segment_database(games_df: pd.DataFrame, geometry: WallGeometry, dt: float = 1 / 60,
                     params: SegmentParams = DEFAULT_PARAMS) -> pd.DataFrame:
    """Instances of every game of ``games_df`` (the ``contact`` column, if any, is not read)."""
    df = games_df.drop(columns=["contact"], errors="ignore")
    per_game = segment_frame(df, geometry, dt, params)
    return instances_frame([i for g in sorted(per_game) for i in per_game[g]], dt)


def score_contact(games_df: pd.DataFrame, geometry: WallGeometry, dt: float = 1 / 60,
                  params: SegmentParams = DEFAULT_PARAMS,
                  instances: dict[int, list[Instance]] | None = None) -> dict:
    """Per-step wall-contact precision and recall against the ``contact`` column, plus counts.

    The only place the ground truth is read: inference and segmentation get the frame without
    it. Returns precision, recall, f1, tp/fp/fn, steps, per-game precision/recall and
    ``counts`` (instances per primitive kind, all five kinds present), counted from
    *instances* (per game, as :func:`segment_frame` gives them) when the caller has them.
    """
    df = _normalise(games_df)
    if "contact" not in df.columns:
        raise ValueError("score_contact needs the ground-truth 'contact' column")
    blind = df.drop(columns=["contact"])
    tp = fp = fn = steps = 0
    per_game = {}
    counts = dict.fromkeys(KINDS, 0)
    for gid, g in blind.groupby("game", sort=True):
        states = g[list(STATE_COLS)].to_numpy(dtype=float)
        pred = infer_contact(states, dt, geometry, params)
        found = (instances[int(gid)] if instances is not None
                 else segment_game(states, dt, geometry, None, int(gid), params))
        for inst in found:
            counts[inst.kind] += 1
        truth = df.loc[g.index, "contact"].to_numpy() > 0
        gtp, gfp, gfn = int((pred & truth).sum()), int((pred & ~truth).sum()), \
            int((~pred & truth).sum())
        tp, fp, fn, steps = tp + gtp, fp + gfp, fn + gfn, steps + len(g)
        per_game[int(gid)] = {"precision": gtp / max(gtp + gfp, 1),
                              "recall": gtp / max(gtp + gfn, 1)}
    prec, rec = tp / max(tp + fp, 1), tp / max(tp + fn, 1)
    return {"precision": prec, "recall": rec, "f1": 2 * prec * rec / max(prec + rec, 1e-12),
            "tp": tp, "fp": fp, "fn": fn, "steps": steps, "per_game": per_game,
            "counts": counts}
