"""The solver's results do not depend on the number of Taichi threads (the P2G partitions and their fixed
summation order, docs/soil_mpm.md "Speed design"): a dig through the active zone run in one process with one
thread and in another with two gives the same particles, stresses and tool forces to the bit. Taichi takes its
thread count once per process, hence the subprocesses.

With `LHD_TI_SERIAL_LOOPS=1` a one-thread run serialises the kernels' loops (`soil_mpm.runtime._serial_loops`):
the same iterations in the same order, but compiled as serial code, so LLVM may round a few operations
differently; the dig then agrees with the parallel schedule's to rounding, and is itself reproducible."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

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
np.savez(sys.argv[4], act=act, f=f, x=d["x"])
print("THREADS", rt["threads"], "MAXACT", int(act.max()), "HASH", h.hexdigest(), "SERIAL", int(rt["serial_loops"]))
'''


def _run(threads: int, serial: int, tmp_path) -> tuple[str, dict]:
    env = dict(os.environ, LHD_TI_THREADS=str(threads), LHD_TI_SERIAL_LOOPS=str(serial))
    env.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".cache" / "taichi"))
    out_npz = tmp_path / f"dig_t{threads}_s{serial}.npz"
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT), str(Path(__file__).parent), str(threads),
                          str(out_npz)], capture_output=True, text=True, env=env, timeout=600, cwd=str(ROOT))
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("THREADS"))
    parts = line.split()
    assert int(parts[1]) == threads and int(parts[3]) > 200, line  # the dig moved soil through the zone
    assert int(parts[7]) == serial, line
    return parts[5], dict(np.load(out_npz))


def test_one_and_two_threads_give_the_same_dig_to_the_bit(tmp_path):
    assert _run(1, 0, tmp_path)[0] == _run(2, 0, tmp_path)[0]


def test_serial_loops_reproduce_and_agree_with_the_parallel_schedule(tmp_path):
    h1, a = _run(1, 1, tmp_path)
    h2, _ = _run(1, 1, tmp_path)
    assert h1 == h2  # deterministic
    _, b = _run(1, 0, tmp_path)
    # the same particles in the zone and the same tool force, to rounding (f32, 24 steps of a dig)
    assert np.array_equal(a["act"], b["act"])
    fa, fb = np.asarray(a["f"]), np.asarray(b["f"])
    assert np.abs(fa - fb).max() <= 1e-3 * np.abs(fb).max() + 1e-6, (fa - fb)
    assert np.abs(a["x"] - b["x"]).max() < 1e-4  # m
