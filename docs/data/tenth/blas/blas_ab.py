"""A single MuckingEnv from the Python API (no `lhd` CLI, so numpy's OpenBLAS keeps its default threads unless the
environment says otherwise): the bench's train_fast dig, three runs; prints the realtime factors."""
import threadpoolctl
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.bench import _run_env
print("blas", [(d["internal_api"], d["num_threads"]) for d in threadpoolctl.threadpool_info()], flush=True)
cfg = load_env_config("env")
env = MuckingEnv(cfg, seed=0)
xs = []
for r in range(3):
    env.reset_pile(pile_shape="convex", seed=0)
    w, n = _run_env(env, 64, 96, False, 0)
    xs.append(round(n * cfg.control_dt / w, 3))
print("x", xs, flush=True)
