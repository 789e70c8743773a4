"""LAGR demonstrations as Minari datasets (``lagr export-minari``): one dataset per behaviour.

Source: ``lagr train``'s model file (``model_<behaviour>.npz``, checked by ``load_model``: the
training instances the learner was fitted on) and, beside it, ``<behaviour>/instances.csv``
(the same rows with their times). An episode is one stretch of consecutive instances of one
training session (a session with several takeovers has several): observations are
``LagrNav-v0``'s (the range rays, then the goal heading; float32), the action of an
observation is the trainer's command there (v, w), clipped to the robot's limits. The
instances are the paper's examples, recorded at the behaviour's record rate (3 Hz, stealth
10 Hz) while the trainer drove at its own control rate: a dataset for imitation, not for
offline RL. So rewards are not recorded (zero), no episode terminates (each is truncated where
the stretch ends), and the last instance's command, which has no next observation, is kept in
the infos (``v_m_s``, ``w_rad_s``, ``speed_m_s``, ``t_s``, ``session`` for every observation).
The dataset's environment is ``LagrNav-v0`` with the behaviour, its worlds and sensor, stepping
at the record rate.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from experiments.config import ConfigError
from experiments.lagr.model import ModelFileError, load_model
from experiments.minari_io import (
    check_dataset_id,
    default_root,
    require_minari,
    write_dataset,
)
from experiments.paths import resolve_path
from sim.lagr.env import command_bounds
from sim.lagr.sim import SimParams
from sim.lagr.world import WorldError, Worlds

DEFAULT_ID = "lfo-lab/lagr-{behaviour}/trainer-v0"


def stretches(session: np.ndarray, t_s: np.ndarray | None, record_hz: float) -> list[np.ndarray]:
    """Row indices of each run of consecutive instances: one session, and (with times) no gap
    of two record periods or more (the trainer was not driving in between)."""
    brk = np.r_[True, session[1:] != session[:-1]]
    if t_s is not None:
        gap = np.diff(t_s)
        brk[1:] |= (gap <= 0) | (gap >= 2.0 / record_hz)
    starts = np.flatnonzero(brk)
    return np.split(np.arange(len(session)), starts[1:])


def behaviour_episodes(arrays: dict[str, np.ndarray], t_s: np.ndarray | None,
                       params: SimParams, record_hz: float) -> tuple[list[dict[str, Any]], int]:
    """The episodes of one behaviour's instances, and how many instances stood alone (a
    stretch of one: no step, left out)."""
    rays = params.rays
    obs = np.column_stack([np.clip(arrays["ranges_m"], 0.0, rays.max_range_m),
                           np.clip(arrays["goal_heading_rad"], -np.pi, np.pi)])
    lo, hi = command_bounds(params)
    commands = np.column_stack([arrays["v_m_s"], arrays["w_rad_s"]])
    actions = np.clip(commands, lo, hi)
    t = np.zeros(len(obs)) if t_s is None else t_s
    episodes, alone = [], 0
    for rows in stretches(arrays["session"], t_s, record_hz):
        if len(rows) < 2:
            alone += 1
            continue
        k = len(rows) - 1
        episodes.append({
            "observations": obs[rows].astype(np.float32),
            "actions": actions[rows[:-1]].astype(np.float32),
            "rewards": np.zeros(k), "terminations": np.zeros(k, bool),
            "truncations": np.r_[np.zeros(k - 1, bool), True],
            "infos": {"v_m_s": commands[rows, 0], "w_rad_s": commands[rows, 1],
                      "speed_m_s": arrays["speed_m_s"][rows], "t_s": t[rows],
                      "session": arrays["session"][rows].astype(np.int64)}})
    return episodes, alone


def instance_times(path: Path, arrays: dict[str, np.ndarray]) -> np.ndarray | None:
    """The instances' times from instances.csv beside the model, if it holds the model's rows
    (same sessions and commands); None if there is no such file."""
    if not path.exists():
        return None
    try:
        df = pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a CSV table ({' '.join(str(exc).split())[:120]})"
                          ) from None
    for col in ("session", "t_s", "v_m_s", "w_rad_s"):
        if col not in df.columns:
            raise ConfigError(f"{path}: missing column {col}")
    if (len(df) != len(arrays["v_m_s"]) or not np.array_equal(df.session, arrays["session"])
            or not np.allclose(df.v_m_s, arrays["v_m_s"])
            or not np.allclose(df.w_rad_s, arrays["w_rad_s"])):
        raise ConfigError(f"{path}: does not hold the model's instances (another run's?)")
    t_s = df.t_s.to_numpy(float)
    if not np.isfinite(t_s).all():
        raise ConfigError(f"{path}: t_s: values that are not finite numbers")
    return t_s


def export_behaviour(models: Path, behaviour: str, dataset_id: str = DEFAULT_ID, *,
                     root: Path | None = None, force: bool = False
                     ) -> tuple[str, Path, int, int]:
    """Export one behaviour's demonstrations; returns (dataset id, folder, episodes, steps)."""
    require_minari()
    import gymnasium as gym

    import sim  # noqa: F401  (registers LagrNav-v0)

    dataset_id = dataset_id.replace("{behaviour}", behaviour)
    root = root or default_root()
    check_dataset_id(dataset_id, root, force)
    model_file = models / f"model_{behaviour}.npz"
    try:
        _, meta, arrays = load_model(model_file)
    except ModelFileError as exc:
        raise ConfigError(f"{exc} (train it with: lagr train --behaviour {behaviour})") from None
    config = meta.get("config") or {}
    try:
        params = SimParams.model_validate(
            ((config.get("behaviours") or {}).get(behaviour) or {}).get("sim", {}))
        worlds = Worlds.load(resolve_path(config.get("worlds", "configs/lagr/worlds.yaml")))
    except (ValueError, WorldError) as exc:
        raise ConfigError(f"{model_file}: meta.config: {' '.join(str(exc).split())[:200]}"
                          ) from None
    if params.rays.n_rays != arrays["ranges_m"].shape[1]:
        raise ConfigError(f"{model_file}: ranges_m: {arrays['ranges_m'].shape[1]} rays, its "
                          f"config's sensor has {params.rays.n_rays}")
    record_hz = float(meta.get("record_hz", 3.0))
    t_s = instance_times(models / behaviour / "instances.csv", arrays)
    episodes, alone = behaviour_episodes(arrays, t_s, params, record_hz)
    if not episodes:
        raise ConfigError(f"{model_file}: no two consecutive instances to make a step of")
    spec = dataclasses.replace(gym.spec("LagrNav-v0"), kwargs={
        "behaviour": behaviour, "worlds": worlds.model_dump(mode="json"),
        "params": params.model_dump(mode="json"), "control_hz": record_hz})
    steps = sum(len(ep["actions"]) for ep in episodes)
    alone_note = f"; {alone} instances that stood alone are left out" if alone else ""
    path = write_dataset(
        dataset_id, episodes, spec, root, force,
        algorithm_name="lfo-lab synthetic trainer (lagr train)", author="lfo-lab",
        description=(f"The synthetic trainer's {behaviour} demonstrations from lagr train: "
                     f"{len(arrays['v_m_s'])} instances at {record_hz:g} Hz in {len(episodes)} "
                     "stretches of consecutive instances; observations LagrNav-v0's (range rays "
                     "in m, then the goal heading in rad), actions the trainer's commands "
                     "(v m/s, w rad/s); rewards not recorded (zero); each stretch's last "
                     f"command in its infos{alone_note}."))
    return dataset_id, path, len(episodes), steps
