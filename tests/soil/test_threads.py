"""The solver's results do not depend on the number of Taichi threads (the P2G partitions and their fixed
summation order, docs/soil_mpm.md "Speed design"): a dig through the active zone run in one process with one
thread and in another with two gives the same particles, stresses and tool forces to the bit. Taichi takes its
thread count once per process, hence the subprocesses."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = r'''
import hashlib, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
from soil_mpm import runtime
rt = runtime.init(threads=int(sys.argv[3]))
from test_zone import small_dig_state
act, f, d = small_dig_state(steps=24)
h = hashlib.sha256()
for a in (act, f, d["x"], d["stress"], d["state"]):
    h.update(np.ascontiguousarray(a).tobytes())
print("THREADS", rt["threads"], "MAXACT", int(act.max()), "HASH", h.hexdigest())
'''


def _run(threads: int) -> str:
    env = dict(os.environ, LHD_TI_THREADS=str(threads))
    env.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".cache" / "taichi"))
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT), str(Path(__file__).parent), str(threads)],
                         capture_output=True, text=True, env=env, timeout=600, cwd=str(ROOT))
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("THREADS"))
    parts = line.split()
    assert int(parts[1]) == threads and int(parts[3]) > 200, line  # the dig moved soil through the zone
    return parts[5]


def test_one_and_two_threads_give_the_same_dig_to_the_bit():
    assert _run(1) == _run(2)
