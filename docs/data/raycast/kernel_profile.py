"""Kernel profile (Taichi's kernel profiler) and phases of one env driven by the ALC for N control steps from a reset
(the approach and the dig): LHD_TI_THREADS=1 .venv/bin/python docs/data/raycast/kernel_profile.py 256"""
import sys
import taichi as ti
_init = ti.init
def init(**kw):
    kw["kernel_profiler"] = True
    return _init(**kw)
ti.init = init
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.bench import _run_env, _phases
cfg = load_env_config("env")
env = MuckingEnv(cfg, seed=0)
env.reset_pile(pile_shape="convex", seed=0)
steps = int(sys.argv[1])
_run_env(env, 0, 2, False, 0)
ti.profiler.clear_kernel_profiler_info()
wall, n = _run_env(env, 0, steps, False, 0, prof=env.world.prof)
ti.sync()
ti.profiler.print_kernel_profiler_info("count")
print("wall per control step ms", round(1e3 * wall / n, 2))
print({k: round(v, 2) for k, v in _phases(env.world.prof, n, wall).items()})
