"""The env's surface and hull measurements: the device scan (CoupledWorld._surface_scan -> MPMSolver.column_tops)
against the numpy paths, timed on the bench's dig (train_fast, convex pile, the ALC, 48 control steps after 64).
From the repository root, one thread: LHD_TI_THREADS=1 python docs/data/affinity/surface_scan_probe.py"""
import time, numpy as np
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.alc import ALC
cfg = load_env_config("env", {})
env = MuckingEnv(cfg, seed=0)
env.reset_pile(pile_shape="convex", seed=0)
env.reset(seed=0, options={"target_y": 0.0})
alc = ALC().bind(env); alc.reset(env.target_y)
w = env.world
T = {}
def tm(name, f):
    t = time.perf_counter(); r = f(); T.setdefault(name, []).append((time.perf_counter() - t) * 1e3); return r
for k in range(64 + 48):
    obs, r, te, tr, info = env.step(alc.act(None))
    if k >= 64:
        w._invalidate()
        tm("device scan (heightmap + hull count)", lambda: w.heightmap(0))
        tm("loaded_mass (cached scan)", lambda: w.loaded_mass(0))
        w._invalidate()
        tm("numpy: positions + mask", lambda: w._bucket_mask(0))
        tm("numpy: heightmap_full", lambda: w.heightmap_full(0))
for k, v in T.items():
    print(f"{k:40s} median {np.median(v):.3f} ms")
from lhd_common.geometry import quat_to_matrix
pos, quat = w.vehicles[0].bucket_pose(); pos = np.asarray(pos, float); R = quat_to_matrix(np.asarray(quat, float))
hw = pos + np.asarray(w.tool.hull_points, float) @ R.T
region = (pos, R, w.hull_eqs, hw.min(axis=0), hw.max(axis=0))
for name, reg in (("with region", region), ("no region", None)):
    t = time.perf_counter()
    for _ in range(200):
        w.soil.column_tops(0, w.hx0, w.hy0, 0.32, w.n_hx, w.n_hy, 0.08, region=reg)
    print(name, (time.perf_counter() - t) / 200 * 1e3, "ms")
t = time.perf_counter()
for _ in range(200):
    w.vehicles[0].bucket_pose()
print("bucket_pose", (time.perf_counter() - t) / 200 * 1e3, "ms")
print("n", w.soil.particle_count(0), "faces", len(w.hull_eqs))
