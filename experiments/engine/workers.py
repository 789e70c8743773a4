"""Executors: a local process pool whose workers die with the main process, and dask.

Pool workers must not outlive the run: a worker left behind by a SIGKILLed main process
holds hundreds of MB and sits blocked on a dead pipe. On Linux each worker asks the kernel
for SIGKILL when its parent dies (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread
also polls ``os.getppid()`` and exits when the parent is gone (the portable fallback, and a
second line of defence).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from typing import Any

from .errors import EngineError, SchedulerAddressError

PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
PARENT_POLL_S = 0.5


def _watch_parent(parent_pid: int, interval: float) -> None:
    while True:
        time.sleep(interval)
        if os.getppid() != parent_pid:  # re-parented: the main process is gone
            os._exit(1)


def worker_init(parent_pid: int, interval: float = PARENT_POLL_S) -> None:
    """Pool initializer: ignore Ctrl-C (the parent handles it) and die with the parent."""
    # Ctrl-C goes to the whole process group; only the parent should react to it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        # The signal follows the *thread* that spawned us: the pool spawns from the thread
        # that calls submit (run_units'), which outlives the pool.
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent_pid, interval), daemon=True,
                     name="parent-watch").start()


def make_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A spawn-context process pool of *workers* processes that die with this process."""
    # No fork: the parent may hold threads (dask, BLAS) and forking those can deadlock.
    # spawn rather than forkserver: each worker gets the parent's *current* sys.path, while a
    # forkserver keeps the sys.path it started with (and would be the workers' parent).
    ctx = multiprocessing.get_context("spawn")
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=worker_init,
                                  initargs=(os.getpid(),))


def hard_stop(pool: cf.ProcessPoolExecutor) -> None:
    """Stop now: cancel queued units and terminate the running ones."""
    pool.shutdown(wait=False, cancel_futures=True)
    # Running units would otherwise finish before the interpreter can exit; _processes is
    # private but the only handle on the workers.
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        with contextlib.suppress(Exception):
            proc.terminate()


# --------------------------------------------------------------------------- dask


def check_scheduler_address(address: str) -> None:
    """Raise SchedulerAddressError unless *address* looks like ``[PROTOCOL://]HOST:PORT``."""
    text = address.strip()
    if not text or any(c.isspace() for c in text):
        raise SchedulerAddressError(address, "empty or contains spaces")
    scheme, sep, loc = text.rpartition("://")
    if not sep:
        scheme, loc = "tcp", text
    if scheme in ("tcp", "tls", "ws", "wss", "ucx"):
        host, colon, port = loc.rpartition(":")
        if not colon or not host.strip("[]"):
            raise SchedulerAddressError(address, "missing host or port")
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise SchedulerAddressError(address, f"bad port {port!r}")
    elif scheme != "inproc":
        raise SchedulerAddressError(address, f"unknown protocol {scheme!r}")


def connect(address: str, connect_timeout_s: float, worker_wait_s: float) -> Any:
    """A distributed Client on *address* with at least one worker, or EngineError."""
    check_scheduler_address(address)
    from distributed import Client

    try:
        client = Client(address, timeout=connect_timeout_s, set_as_default=False)
    except ValueError as exc:  # distributed's own address parser
        raise SchedulerAddressError(address, str(exc)) from None
    except (OSError, TimeoutError) as exc:
        raise EngineError(f"cannot reach the dask scheduler at {address} within "
                          f"{connect_timeout_s:g} s ({type(exc).__name__}: {exc})") from None
    try:
        client.wait_for_workers(1, timeout=worker_wait_s)
    except (OSError, TimeoutError):
        client.close()
        raise EngineError(no_workers_message(address, worker_wait_s)) from None
    except BaseException:
        client.close()
        raise
    return client


def no_workers_message(address: str, waited_s: float) -> str:
    return (f"the dask scheduler at {address} has had no workers for {waited_s:g} s "
            f"(start some with `dask worker {address}`, or wait longer with --worker-wait)")


def worker_count(client: Any) -> int:
    """Threads the scheduler's workers offer right now (0 if it cannot say)."""
    try:
        return int(sum(client.nthreads().values()))
    except Exception:  # a lost scheduler also means no workers
        return 0
