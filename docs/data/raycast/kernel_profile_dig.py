"""Kernel profile of `lhd bench env`'s timed dig only (64 untimed ALC steps from a reset, then N profiled); optional
argv[2]: soil_mpm.solver.SERIAL_P2G_BELOW (0: the P2G always on the pool). The sitting's pairs also switched the
column scan, before it became serial for good: docs/soil_mpm.md "Speed design".
LHD_TI_THREADS=2 .venv/bin/python docs/data/raycast/kernel_profile_dig.py 192 [p2g_below]"""
import sys
import time
import taichi as ti
_init = ti.init
def init(**kw):
    kw["kernel_profiler"] = True
    return _init(**kw)
ti.init = init
from soil_mpm import solver as _solver
if len(sys.argv) > 2:
    _solver.SERIAL_P2G_BELOW = int(sys.argv[2])
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.alc import ALC
from lhd_taichi.bench import _phases
env = MuckingEnv(load_env_config("env"), seed=0)
env.reset_pile(pile_shape="convex", seed=0)
steps = int(sys.argv[1])
env.reset(seed=0, options={"target_y": 0.0})
alc = ALC().bind(env); alc.reset(env.target_y)
prof = env.world.prof
nact = []
for k in range(64 + steps):
    if k == 64:
        ti.sync(); ti.profiler.clear_kernel_profiler_info(); prof.reset(); prof.enabled = True; t0 = time.perf_counter()
    obs, r, te, tr, info = env.step(alc.act(None))
    if k >= 64:
        nact.append(int(env.world.soil._rb[0, 22]) if hasattr(env.world.soil, "_rb") else 0)
    if te or tr:
        env.reset(); alc.reset(env.target_y)
wall = time.perf_counter() - t0
ti.sync()
ti.profiler.print_kernel_profiler_info("count")
print("wall per control step ms", round(1e3 * wall / steps, 2), "mean active", sum(nact) / len(nact))
print({k: round(v, 2) for k, v in _phases(prof, steps, wall).items()})
