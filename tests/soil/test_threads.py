"""The solver's results do not depend on the number of Taichi threads (the P2G partitions and their fixed
summation order, docs/soil_mpm.md "Speed design"): a dig through the active zone run in one process with one
thread and in another with two gives the same particles, stresses and tool forces to the bit. Taichi takes its
thread count once per process, hence the subprocesses.

With `LHD_TI_SERIAL_LOOPS=1` a one-thread run serialises the kernels' loops (`soil_mpm.runtime._serial_loops`):
the same iterations in the same order. With the step in one launch (soil_mpm/step.py, the CPU's default) that is
the same code with one task and the same bits; with a launch a phase (`LHD_SOIL_ONE_LAUNCH=0`, the path off the
CPU) the serial code compiles differently, so LLVM may round a few operations differently; the dig then agrees
with the parallel schedule's to rounding, and is itself reproducible."""
import ast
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
import os
from soil_mpm import solver
if "TEST_SERIAL_P2G_BELOW" in os.environ:  # where the P2G leaves the pool for the calling thread
    solver.SERIAL_P2G_BELOW = int(os.environ["TEST_SERIAL_P2G_BELOW"])
USED = set()
if os.environ.get("TEST_ALTERNATE_TASKS") == "1":  # k_step's task count flipped between 2 and 1 every step
    _step = solver.MPMSolver.step
    def _flipping_step(self, *a, **kw):
        t = self.__dict__["step_tasks"]
        USED.add(t)
        try:
            return _step(self, *a, **kw)
        finally:
            self.__dict__["step_tasks"] = 3 - t
    solver.MPMSolver.step = _flipping_step
from test_zone import small_dig_state
act, f, d = small_dig_state(steps=24)
h = hashlib.sha256()
for a in (act, f, d["x"], d["stress"], d["state"]):
    h.update(np.ascontiguousarray(a).tobytes())
np.savez(sys.argv[4], act=act, f=f, x=d["x"])
import os
from soil_mpm import affinity
cpus = sorted(tuple(sorted(os.sched_getaffinity(t))) for t in affinity.PINNED)
print("THREADS", rt["threads"], "MAXACT", int(act.max()), "HASH", h.hexdigest(), "SERIAL", int(rt["serial_loops"]),
      "PINNED", rt["pinned_workers"], "CPUS", repr(cpus).replace(" ", ""), "TASKS", ",".join(map(str, sorted(USED))) or "-")
'''


def _run(threads: int, serial: int, tmp_path, pin: int = 1, pinned: list | None = None,
         p2g_serial_below: int | None = None, one_launch: int = 1, alternate: int = 0) -> tuple[str, dict]:
    env = dict(os.environ, LHD_TI_THREADS=str(threads), LHD_TI_SERIAL_LOOPS=str(serial), LHD_TI_PIN_THREADS=str(pin),
               LHD_SOIL_ONE_LAUNCH=str(one_launch), TEST_ALTERNATE_TASKS=str(alternate))
    if p2g_serial_below is not None:
        env["TEST_SERIAL_P2G_BELOW"] = str(p2g_serial_below)
    env.setdefault("TI_OFFLINE_CACHE_FILE_PATH", str(ROOT / ".cache" / "taichi"))
    out_npz = tmp_path / f"dig_t{threads}_s{serial}_p{pin}_b{p2g_serial_below}_o{one_launch}_a{alternate}.npz"
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(ROOT), str(Path(__file__).parent), str(threads),
                          str(out_npz)], capture_output=True, text=True, env=env, timeout=600, cwd=str(ROOT))
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("THREADS"))
    parts = line.split()
    assert int(parts[1]) == threads and int(parts[3]) > 200, line  # the dig moved soil through the zone
    assert int(parts[7]) == serial, line
    if pinned is not None:
        pinned.extend([int(parts[9]), ast.literal_eval(parts[11])])
    if alternate:
        assert parts[13] == "1,2", line  # both task counts ran
    return parts[5], dict(np.load(out_npz))


def test_one_and_two_threads_give_the_same_dig_to_the_bit(tmp_path):
    assert _run(1, 0, tmp_path)[0] == _run(2, 0, tmp_path)[0]


def test_the_p2g_on_the_calling_thread_or_on_the_pool_gives_the_same_dig(tmp_path):
    """The step as separate launches (LHD_SOIL_ONE_LAUNCH=0, the path off the CPU), two threads: the P2G of a small
    active set runs on the calling thread (MPMSolver.serial_p2g_below), a large one on the pool; the same partitions
    in the same order, so the same bits either way."""
    assert _run(2, 0, tmp_path, p2g_serial_below=0, one_launch=0)[0] == \
        _run(2, 0, tmp_path, p2g_serial_below=10 ** 9, one_launch=0)[0]


def test_the_task_count_changed_every_step_keeps_the_bits(tmp_path):
    """Two threads, k_step's task count flipped between 2 and 1 every step (LHD_SOIL_STEP_TASKS may set either): the
    same dig to the bit as with two tasks throughout."""
    assert _run(2, 0, tmp_path, alternate=1)[0] == _run(2, 0, tmp_path)[0]


def test_one_launch_and_separate_launches_agree_to_rounding(tmp_path):
    """soil_mpm/step.py's one-launch step against the launch-a-phase path (the GPU's): the same functions in a
    different kernel, so LLVM may round a few operations differently; the same particles in the zone and the same
    tool force to rounding over the dig."""
    _, a = _run(2, 0, tmp_path, one_launch=1)
    _, b = _run(2, 0, tmp_path, one_launch=0)
    assert np.array_equal(a["act"], b["act"])
    fa, fb = np.asarray(a["f"]), np.asarray(b["f"])
    assert np.abs(fa - fb).max() <= 1e-3 * np.abs(fb).max() + 1e-6, (fa - fb)
    assert np.abs(a["x"] - b["x"]).max() < 1e-4  # m


def test_two_threads_pin_one_pool_worker_per_core_and_keep_the_bits(tmp_path):
    """soil_mpm/affinity.py: with two threads the runtime pins Taichi's two pool workers to two distinct CPUs (where
    exactly two are allowed, as on this project's machines), and the dig is the same to the bit as unpinned."""
    info: list = []
    h_pin = _run(2, 0, tmp_path, pin=1, pinned=info)[0]
    if len(os.sched_getaffinity(0)) == 2:  # one thread per allowed CPU: pinned (else left to the OS)
        assert info[0] == 2, info
        assert len(info[1]) == 2 and all(len(c) == 1 for c in info[1]) and info[1][0] != info[1][1], info
    else:
        assert info[0] == 0, info
    off: list = []
    assert _run(2, 0, tmp_path, pin=0, pinned=off)[0] == h_pin
    assert off[0] == 0 and off[1] == [], off


def test_serial_loops_give_the_parallel_schedules_bits(tmp_path):
    """With the step in one launch (soil_mpm/step.py) the serialised kernel is the parallel one's code with one task:
    the same bits (on the launch-a-phase path the two compile differently and agree to rounding, checked below)."""
    h1, _ = _run(1, 1, tmp_path)
    assert h1 == _run(1, 1, tmp_path)[0]  # deterministic
    assert h1 == _run(1, 0, tmp_path)[0] == _run(2, 0, tmp_path)[0]


def test_serial_loops_reproduce_and_agree_with_the_parallel_schedule_on_separate_launches(tmp_path):
    h1, a = _run(1, 1, tmp_path, one_launch=0)
    h2, _ = _run(1, 1, tmp_path, one_launch=0)
    assert h1 == h2  # deterministic
    _, b = _run(1, 0, tmp_path, one_launch=0)
    # the same particles in the zone and the same tool force, to rounding (f32, 24 steps of a dig)
    assert np.array_equal(a["act"], b["act"])
    fa, fb = np.asarray(a["f"]), np.asarray(b["f"])
    assert np.abs(fa - fb).max() <= 1e-3 * np.abs(fb).max() + 1e-6, (fa - fb)
    assert np.abs(a["x"] - b["x"]).max() < 1e-4  # m


def test_a_bad_pin_setting_is_named_before_taichi_starts():
    env = dict(os.environ, LHD_TI_PIN_THREADS="yes")
    code = ("from soil_mpm import runtime\n"
            "try:\n    runtime.init(threads=2)\nexcept runtime.RuntimeConfigError as e:\n    print('ERR', e)\n"
            "print('STATE', runtime.settings())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120,
                         cwd=str(ROOT))
    assert "ERR" in out.stdout and "LHD_TI_PIN_THREADS" in out.stdout, out.stdout + out.stderr[-2000:]
    assert "STATE None" in out.stdout  # Taichi not started: a corrected call may still init
