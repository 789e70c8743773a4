"""The saved LAGR model: training data + the config that made it, in one ``.npz`` file.

Format ``lfo-lab/lagr-model`` version 1 (numpy ``.npz``, no pickles):

- ``ranges_m`` (n, n_rays) float64: range rays of each training instance
- ``goal_heading_rad`` (n,), ``v_m_s`` (n,), ``w_rad_s`` (n,): goal heading and trainer command
- ``speed_m_s`` (n,): the robot's forward speed at the instance (used only with ``use_speed``)
- ``session`` (n,) int: training session of each instance
- ``ray_angles_rad`` (n_rays,): ray directions relative to the heading, right to left
- ``meta``: a JSON string: format, version, behaviour, learner parameters, ray parameters,
  record rate, seed, and the full resolved experiment config

Loading refits the learner (PCA + KD-trees) from the stored data, which is deterministic and
takes milliseconds, so the file never holds fitted objects.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from experiments.engine import atomic_path
from learn.boosted import BoostedCommands
from learn.example_nn import ExampleNN

FORMAT = "lfo-lab/lagr-model"
VERSION = 1
ARRAYS = ("ranges_m", "goal_heading_rad", "v_m_s", "w_rad_s", "speed_m_s", "session",
          "ray_angles_rad")
LEARNER_KEYS = ("n_components", "n_bins", "n_neighbors", "use_speed", "speed_scale")


class ModelFileError(ValueError):
    """A model file that cannot be used; the message is one line naming the file and key."""


def learner_inputs(ranges: np.ndarray, heading: np.ndarray, speed: np.ndarray | None,
                   use_speed: bool) -> np.ndarray:
    """The learner's input rows: ranges, (speed), goal heading."""
    cols = [ranges] + ([np.asarray(speed)[:, None]] if use_speed else []) + [heading[:, None]]
    return np.hstack(cols)


def build_learner(arrays: dict[str, np.ndarray], learner: dict
                  ) -> ExampleNN | BoostedCommands:
    """Fit the learner on a model's arrays with the given learner parameters (``kind``
    ``boost``: :class:`learn.boosted.BoostedCommands` on ranges and goal heading)."""
    y = np.column_stack([arrays["v_m_s"], arrays["w_rad_s"]])
    if learner.get("kind", "nearest") == "boost":
        X = learner_inputs(arrays["ranges_m"], arrays["goal_heading_rad"], None, False)
        return BoostedCommands().fit(X, y)
    model = ExampleNN(**{k: learner[k] for k in LEARNER_KEYS})
    X = learner_inputs(arrays["ranges_m"], arrays["goal_heading_rad"], arrays["speed_m_s"],
                       bool(learner["use_speed"]))
    return model.fit(X, y)


def save_model(path: Path, arrays: dict[str, np.ndarray], meta: dict) -> None:
    """Write the model file atomically."""
    missing = [k for k in ARRAYS if k not in arrays]
    if missing:
        raise ValueError(f"model arrays missing: {', '.join(missing)}")
    full = {"format": FORMAT, "version": VERSION, **meta}
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(full, sort_keys=True)),
                 **{k: np.asarray(arrays[k]) for k in ARRAYS})


def _check_learner(path: Path, learner: dict, n: int, n_rays: int) -> None:
    """The learner parameters against the arrays: types, ranges, and n_components no more
    than the ranges it projects (the learner would quietly cap it and report the cap)."""
    for key in ("n_components", "n_bins", "n_neighbors"):
        value = learner[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ModelFileError(f"{path}: meta.learner.{key}: {value!r} is not a positive "
                                 "integer")
    if learner["n_components"] > n_rays:
        raise ModelFileError(f"{path}: meta.learner.n_components: {learner['n_components']} is "
                             f"more than the {n_rays} range rays it projects (ranges_m)")
    if learner["n_neighbors"] > n:
        raise ModelFileError(f"{path}: meta.learner.n_neighbors: {learner['n_neighbors']} is "
                             f"more than the {n} training instances")
    if not isinstance(learner["use_speed"], bool):
        raise ModelFileError(f"{path}: meta.learner.use_speed: {learner['use_speed']!r} is not "
                             "true or false")
    scale = learner["speed_scale"]
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not (
            np.isfinite(scale) and scale > 0):
        raise ModelFileError(f"{path}: meta.learner.speed_scale: {scale!r} is not a positive "
                             "number")


def load_model(path: str | Path) -> tuple[ExampleNN, dict, dict[str, np.ndarray]]:
    """Read a model file and refit its learner; returns (learner, meta, arrays).

    Raises :class:`ModelFileError` naming the file and the offending key.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            contents = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ModelFileError(f"{path}: file not found") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        # np.load takes anything that is not an .npz or .npy for a pickle, which it refuses.
        why = "not a numpy .npz archive" if "pickle" in str(exc) else " ".join(str(exc).split())
        raise ModelFileError(f"{path}: not a model file ({why})") from None
    if "meta" not in contents:
        raise ModelFileError(f"{path}: meta: missing")
    try:
        meta = json.loads(str(contents["meta"]))
    except json.JSONDecodeError:
        raise ModelFileError(f"{path}: meta: not valid JSON") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{path}: meta.format: expected {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise ModelFileError(f"{path}: meta.version: {meta.get('version')!r} is not {VERSION}")
    for key in ARRAYS:
        if key not in contents:
            raise ModelFileError(f"{path}: {key}: missing")
    arrays = {k: contents[k] for k in ARRAYS}
    for key, arr in arrays.items():
        # Numbers only ("iu": session numbers, "f": the rest); a string or bool array would
        # fit or compare without an error and give nonsense.
        kinds = "iu" if key == "session" else "iuf"
        if arr.dtype.kind not in kinds:
            raise ModelFileError(f"{path}: {key}: dtype {arr.dtype} is not "
                                 f"{'an integer' if key == 'session' else 'a numeric'} type")
        if arr.ndim != (2 if key == "ranges_m" else 1):
            raise ModelFileError(f"{path}: {key}: {arr.ndim}-D, expected "
                                 f"{2 if key == 'ranges_m' else 1}-D")
    n = len(arrays["v_m_s"])
    ranges = arrays["ranges_m"]
    if ranges.ndim != 2 or ranges.shape[0] != n or ranges.shape[1] != len(
            arrays["ray_angles_rad"]):
        raise ModelFileError(f"{path}: ranges_m: shape {ranges.shape} does not match "
                             f"{n} instances x {len(arrays['ray_angles_rad'])} rays")
    for key in ("goal_heading_rad", "w_rad_s", "speed_m_s", "session"):
        if arrays[key].shape != (n,):
            raise ModelFileError(f"{path}: {key}: shape {arrays[key].shape}, expected ({n},)")
    if n == 0:
        raise ModelFileError(f"{path}: v_m_s: no training instances")
    if ranges.shape[1] == 0:
        raise ModelFileError(f"{path}: ray_angles_rad: no rays")
    for key in ("ranges_m", "goal_heading_rad", "v_m_s", "w_rad_s", "speed_m_s",
                "ray_angles_rad"):
        if not np.all(np.isfinite(arrays[key])):
            raise ModelFileError(f"{path}: {key}: non-finite values")
    if np.any(ranges < 0):
        raise ModelFileError(f"{path}: ranges_m: negative ranges")
    learner = meta.get("learner")
    if not isinstance(learner, dict) or any(k not in learner for k in LEARNER_KEYS):
        raise ModelFileError(f"{path}: meta.learner: expected keys {', '.join(LEARNER_KEYS)}")
    _check_learner(path, learner, n, ranges.shape[1])
    try:
        model = build_learner(arrays, learner)
    except (ValueError, TypeError) as exc:
        raise ModelFileError(f"{path}: meta.learner: {' '.join(str(exc).split())}") from None
    return model, meta, arrays
