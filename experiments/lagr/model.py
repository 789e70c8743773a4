"""The saved LAGR model: training data + the config that made it, in one ``.npz`` file.

Format ``lfo-lab/lagr-model`` version 1 (numpy ``.npz``, no pickles):

- ``ranges_m`` (n, n_rays) float64: range rays of each training instance
- ``goal_heading_rad`` (n,), ``v_m_s`` (n,), ``w_rad_s`` (n,): goal heading and trainer command
- ``speed_m_s`` (n,): the robot's forward speed at the instance (used only with ``use_speed``)
- ``session`` (n,) int: training session of each instance
- ``ray_angles_rad`` (n_rays,): ray directions relative to the heading, right to left
- ``meta``: a JSON string: format, version, behaviour, learner parameters, ray parameters,
  record rate, seed, and the full resolved experiment config

Loading checks everything the loader and ``lagr eval`` use: the arrays (numeric, finite,
consistent shapes), the learner parameters against them (the rule ``lagr train``'s config
checks too: :func:`~experiments.lagr.train_config.learner_problem`), the behaviour, and the
config that made the file (a valid ``lagr train`` config whose learner, rays and record rate
are the file's), so a file either loads whole or is refused with one line.

Loading refits the learner (PCA + KD-trees) from the stored data, which is deterministic and
takes milliseconds, so the file never holds fitted objects.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from experiments.engine import atomic_path
from experiments.lagr.train_config import TrainConfig, learner_problem
from learn.lagr.boosted import BoostedCommands
from learn.lagr.example_nn import ExampleNN
from sim.lagr.world import BEHAVIOURS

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
    ``boost``: :class:`learn.lagr.boosted.BoostedCommands` on ranges and goal heading)."""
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
    """The learner parameters against the arrays (types, ranges, n_components no more than the
    ranges it projects)."""
    found = learner_problem(learner, n_rays, n)
    if found is not None:
        what = found[1].replace("range rays it projects", "range rays it projects (ranges_m)")
        raise ModelFileError(f"{path}: meta.learner.{found[0]}: {what}")


def _check_config(path: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """The behaviour and the config that made the file: what ``lagr eval`` drives it with."""
    behaviour = meta.get("behaviour")
    if behaviour not in BEHAVIOURS:
        raise ModelFileError(f"{path}: meta.behaviour: {behaviour!r} is not one of "
                             f"{', '.join(BEHAVIOURS)}")
    if not isinstance(meta.get("config"), dict):
        raise ModelFileError(f"{path}: meta.config: missing (the lagr train config that made "
                             "the file)")
    try:
        cfg = TrainConfig.model_validate(meta["config"])
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"])
        msg = str(err["msg"]).removeprefix("Value error, ")
        raise ModelFileError(f"{path}: meta.config{'.' + key if key else ''}: "
                             f"{' '.join(msg.split())}") from None
    own = cfg.learner.model_dump()
    differs = [k for k in LEARNER_KEYS if meta["learner"][k] != own[k]]
    if differs:
        raise ModelFileError(f"{path}: meta.learner.{differs[0]}: {meta['learner'][differs[0]]!r}"
                             f", but meta.config.learner.{differs[0]} is {own[differs[0]]!r}")
    bcfg = getattr(cfg.behaviours, behaviour)
    angles = bcfg.sim.rays.angles()
    given = arrays["ray_angles_rad"]
    if given.shape != angles.shape or not np.allclose(given, angles, atol=1e-9):
        raise ModelFileError(f"{path}: ray_angles_rad: {len(given)} rays, but meta.config's "
                             f"behaviours.{behaviour}.sim.rays gives {len(angles)} over "
                             f"{bcfg.sim.rays.spread_deg:g} deg (the rays the robot would see)")
    if meta.get("record_hz") != bcfg.record_hz:
        raise ModelFileError(f"{path}: meta.record_hz: {meta.get('record_hz')!r}, but "
                             f"meta.config's behaviours.{behaviour}.record_hz is "
                             f"{bcfg.record_hz:g}")


def load_model(path: str | Path) -> tuple[ExampleNN, dict, dict[str, np.ndarray]]:
    """Read a model file and refit its learner; returns (learner, meta, arrays).

    Raises :class:`ModelFileError` naming the file and the offending key.
    """
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
        if isinstance(data, np.lib.npyio.NpzFile):
            with data:
                contents = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ModelFileError(f"{path}: file not found") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        # np.load takes anything that is not an .npz or .npy for a pickle, which it refuses.
        why = "not a numpy .npz archive" if "pickle" in str(exc) else " ".join(str(exc).split())
        raise ModelFileError(f"{path}: not a model file ({why})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):  # a .npy file: one array
        raise ModelFileError(f"{path}: not a model file (a single numpy array, not the .npz "
                             "archive lagr train writes)")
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
    _check_config(path, meta, arrays)
    try:
        model = build_learner(arrays, learner)
    except (ValueError, TypeError) as exc:
        raise ModelFileError(f"{path}: meta.learner: {' '.join(str(exc).split())}") from None
    return model, meta, arrays
