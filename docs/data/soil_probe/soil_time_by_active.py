"""Soil CPU time of three tuned-ALC loadings (concave pile, random targets, seed 0, after a warm-up loading), by
kernel and by the active count at the start of each soil step (0, <100, <1000, <3000, more), with the mean active
count over the substeps. VS=<v_sleep> TS=<t_sleep> set the merge thresholds. The solver's step is wrapped after the
warm-up (a pile settled in the timed part counts too: run twice). Usage: PYTHONPATH=. python this_file."""
import sys, time, json, collections
import numpy as np
from lhd_taichi.alc import load_alc_config, measurements_only
from lhd_taichi.config import load_env_config
from lhd_taichi.bench import run_alc_loadings
from lhd_taichi.envs import MuckingEnv
import os
over = {"pile": {"loadings_per_pile": 4}}
if os.environ.get("VS"): over["soil_overrides"] = {"sleep": {"v_sleep": float(os.environ["VS"]), "t_sleep": float(os.environ["TS"])}}
cfg = measurements_only(load_env_config("env_eval", over))
env = MuckingEnv(cfg, seed=0)
acfg = load_alc_config("alc_tuned")
run_alc_loadings(cfg, acfg, piles=["convex"], loadings=1, seed=0, position_mode="random", progress=False, env=env)
solver = env.unwrapped.world.soil if hasattr(env.unwrapped, "world") else None
if solver is None:
    for k, v in vars(env.unwrapped).items():
        print(k, type(v))
print(type(solver), solver.NX, solver.NY, solver.NZ)
stats = collections.defaultdict(lambda: [0, 0.0, 0.0])
cur = {"n": 0}
def wrap(name):
    f = getattr(solver, name)
    def g(*a):
        t = time.perf_counter(); c = time.process_time()
        r = f(*a)
        n = cur["n"]; b = 0 if n == 0 else (1 if n < 100 else (2 if n < 1000 else (3 if n < 3000 else 4)))
        s = stats[(name, b)]; s[0] += 1; s[1] += time.perf_counter() - t; s[2] += time.process_time() - c
        return r
    return g
orig_step = solver.step
def step(*a, **k):
    cur["n"] = int(solver.n_act.to_numpy()[0])
    t = time.process_time()
    r = orig_step(*a, **k)
    s = stats[("STEP", 0 if cur["n"] == 0 else (1 if cur["n"] < 100 else (2 if cur["n"] < 1000 else (3 if cur["n"] < 3000 else 4))))]
    s[0] += 1; s[2] += time.process_time() - t
    ps = stats[("PS", 0)]; ps[0] += r.substeps; ps[1] += cur["n"] * r.substeps; ps[2] += time.process_time() - t
    return r
for name in ("k_p2g", "k_substep", "k_zone_update", "k_readback"):
    fk = "_fk_" + name[2:]  # the direct launches of soil_mpm/launch.py, where the solver has them
    object.__setattr__(solver, fk if hasattr(solver, fk) else name, wrap(fk if hasattr(solver, fk) else name))
object.__setattr__(solver, "step", step)
t, c = time.perf_counter(), time.process_time()
recs = run_alc_loadings(cfg, acfg, piles=["concave"], loadings=3, seed=0, position_mode="random", progress=False, env=env)
ps = stats[("PS", 0)]; print("SUBSTEPS", ps[0], "MEAN_ACTIVE", round(ps[1] / ps[0]), "SOIL_CPU", round(ps[2], 2))
print("TIME", round(time.perf_counter() - t, 2), "CPU", round(time.process_time() - c, 2), "MASS", [round(r["mass"], 3) for r in recs])
for k in sorted(stats):
    n, w, cpu = stats[k]
    print(k, n, f"cpu total {cpu:.2f} s, per call {1e6*cpu/max(n,1):.0f} us, wall per call {1e6*w/max(n,1):.0f} us")
