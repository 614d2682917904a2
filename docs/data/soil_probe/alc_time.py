"""Time tuned-ALC loadings in one process after a warm-up loading: CPU seconds for 3 loadings of the concave pile
(random targets, seed 0), with their masses for a bit-level comparison between code versions.
Usage (repository root, or a worktree of another commit): PYTHONPATH=. python docs/data/soil_probe/alc_time.py"""
import sys, time, json
from lhd_taichi.alc import load_alc_config, measurements_only
from lhd_taichi.config import load_env_config
from lhd_taichi.bench import run_alc_loadings
from lhd_taichi.envs import MuckingEnv
cfg = measurements_only(load_env_config("env_eval", {"pile": {"loadings_per_pile": 4}}))
env = MuckingEnv(cfg, seed=0)
acfg = load_alc_config("alc_tuned")
run_alc_loadings(cfg, acfg, piles=["convex"], loadings=1, seed=0, position_mode="random", progress=False, env=env)  # warm
t, c = time.perf_counter(), time.process_time()
recs = run_alc_loadings(cfg, acfg, piles=["concave"], loadings=3, seed=0, position_mode="random", progress=False, env=env)
print("TIME", round(time.perf_counter() - t, 2), "CPU", round(time.process_time() - c, 2), "DUR", round(sum(r["duration"] for r in recs), 2),
      "MASS", [round(r["mass"], 6) for r in recs])
