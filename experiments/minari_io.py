"""Minari datasets written by the exporters (``maze export-minari``, ``lagr export-minari``).

Minari is an optional extra (``pip install -e '.[minari]'``). A dataset is written under a
temporary folder beside its final place and moved there when complete, so an interrupted
export leaves nothing that looks like a dataset; an existing dataset is replaced only when
asked (``force``).
"""

from __future__ import annotations

import os
import shutil
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from experiments.config import ConfigError
from experiments.paths import REPO_ROOT

MINARI_HINT = "pip install -e '.[minari]'"


def portable_path(path: Path) -> str:
    """*path* relative to the repository if inside it (the envs resolve such paths from the
    repository too), else absolute."""
    path = path.resolve()
    try:
        return str(path.relative_to(REPO_ROOT))
    except ValueError:
        return str(path)


def require_minari():
    """The minari module, or a ConfigError (exit status 2) saying how to install it."""
    try:
        import minari
    except ImportError:
        raise ConfigError(f"minari: not installed (the optional extra: {MINARI_HINT})") from None
    return minari


@contextmanager
def datasets_root(root: Path) -> Iterator[None]:
    """Minari's datasets folder set to *root* while inside (it reads the variable each call)."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def check_dataset_id(dataset_id: str, root: Path, force: bool) -> str | None:
    """*dataset_id*'s namespace, after checking it is a Minari id not taken under *root*
    (unless *force*); a ConfigError (exit status 2) otherwise."""
    require_minari()
    from minari.dataset.minari_dataset import parse_dataset_id

    try:
        namespace, _, _ = parse_dataset_id(dataset_id)
    except ValueError as exc:
        raise ConfigError(f"--dataset-id: {' '.join(str(exc).split())}") from None
    if (root / dataset_id).exists() and not force:
        raise ConfigError(f"--dataset-id {dataset_id}: already exists in {root} "
                          "(--force replaces it)")
    return namespace


def default_root() -> Path:
    """Minari's own datasets folder: $MINARI_DATASETS_PATH, else ~/.minari/datasets."""
    env = os.environ.get("MINARI_DATASETS_PATH")
    return Path(env) if env else Path.home() / ".minari" / "datasets"


def write_dataset(dataset_id: str, episodes: list[dict[str, Any]], env_spec, root: Path,
                  force: bool, **metadata: Any) -> Path:
    """Create the Minari dataset *dataset_id* under *root* from episode dicts; an existing one
    is refused (``force``: replaced). Written under a temporary root, then moved into place."""
    minari = require_minari()
    from minari.data_collector import EpisodeBuffer
    from minari.namespace import NAMESPACE_METADATA_FILENAME, namespace_hierarchy

    namespace = check_dataset_id(dataset_id, root, force)
    final = root / dataset_id
    root.mkdir(parents=True, exist_ok=True)
    tmp = root / f".export-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        with datasets_root(tmp), warnings.catch_warnings():
            # Minari's advice on metadata we leave unset (an author's email, a permalink).
            warnings.filterwarnings("ignore", category=UserWarning, module="minari")
            buffers = [EpisodeBuffer(id=i, **ep) for i, ep in enumerate(episodes)]
            minari.create_dataset_from_buffers(dataset_id, buffers, env=env_spec,
                                               eval_env=env_spec, data_format="hdf5", **metadata)
        if final.exists():
            shutil.rmtree(final)
        final.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / dataset_id, final)
        for ns in namespace_hierarchy(namespace):  # each namespace's record, where missing
            record = root / ns / NAMESPACE_METADATA_FILENAME
            if not record.exists():
                shutil.copyfile(tmp / ns / NAMESPACE_METADATA_FILENAME, record)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


