"""Two processes meeting the same cached kernel on a cold cache: one compiles, the other
waits and loads its code (common.jit_lock)."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

KERNEL = """
import common.jit_cache  # installs the lock
from numba import njit

@njit(cache=True)
def f(x):
    s = 0.0
    for i in range(x):
        s += i ** 0.5
    return s
"""

WORKER = """
import json, sys, time
from pathlib import Path
import kern
Path(sys.argv[1] + ".ready").touch()
while not Path("go").exists():
    time.sleep(0.005)
kern.f(10)
print(json.dumps({"misses": sum(kern.f.stats.cache_misses.values()),
                  "hits": sum(kern.f.stats.cache_hits.values())}))
"""


def test_a_kernel_is_compiled_once_by_processes_started_together(tmp_path):
    (tmp_path / "kern.py").write_text(KERNEL)
    (tmp_path / "worker.py").write_text(WORKER)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(ROOT), str(tmp_path)]))
    procs = [subprocess.Popen([sys.executable, "worker.py", str(k)], cwd=tmp_path, env=env,
                              stdout=subprocess.PIPE, text=True) for k in range(2)]
    deadline = time.monotonic() + 120
    while not all((tmp_path / f"{k}.ready").exists() for k in range(2)):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.01)
    (tmp_path / "go").touch()  # both call the kernel within milliseconds of each other
    stats = [json.loads(p.communicate(timeout=120)[0]) for p in procs]
    # without the lock both miss the cache and compile (a compile takes far longer than the
    # go file's polling interval)
    assert sorted(s["misses"] for s in stats) == [0, 1]
    assert sorted(s["hits"] for s in stats) == [0, 1]
    assert (tmp_path / "cache" / "locks" / "kern.f").exists()
