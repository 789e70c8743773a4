"""Resumable, reproducible run engine: seeded units, atomic storage, manifests, locks."""

from .atomic import (
    atomic_path,
    write_bytes_atomic,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)
from .code_key import current_code_key, source_hash
from .errors import EngineError, OutDirError, OutDirInUse, RunRefused, SchedulerAddressError
from .runner import ERROR_LOG, Unit, UnitFailed, concat_tables, run_units, unit_name
from .seeds import rng, seed_sequence
from .session import run_session

__all__ = [
    "ERROR_LOG",
    "EngineError",
    "OutDirError",
    "OutDirInUse",
    "RunRefused",
    "SchedulerAddressError",
    "Unit",
    "UnitFailed",
    "atomic_path",
    "concat_tables",
    "current_code_key",
    "rng",
    "run_session",
    "run_units",
    "seed_sequence",
    "source_hash",
    "unit_name",
    "write_bytes_atomic",
    "write_csv_atomic",
    "write_json_atomic",
    "write_text_atomic",
]
