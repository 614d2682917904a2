"""Microbenchmarks of the observation's parts after 100 ALC control steps (one env): LHD_TI_THREADS=1 .venv/bin/python docs/data/raycast/obs_parts.py"""
import time, numpy as np
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.bench import _run_env
env = MuckingEnv(load_env_config("env"), seed=0)
env.reset_pile(pile_shape="convex", seed=0)
_run_env(env, 0, 100, False, 0)
core = env.core; w = env.world; m = core.last_m
def T(name, f, n=300):
    f()
    t0 = time.perf_counter()
    for _ in range(n): f()
    print(f"{name:28s} {1e6*(time.perf_counter()-t0)/n:8.1f} us")
T("heightmap(col tops)", lambda: (w._hm_cache.clear(), w.heightmap(0)))
T("vehicle_boxes", lambda: w.vehicle_boxes(0))
T("scene (all)", lambda: (w._hm_cache.clear(), core.scene(with_vehicle=True)))
sc = core.scene(with_vehicle=True)
T("lidar_rays", lambda: w.lidar_rays(0))
o, d = w.lidar_rays(0)
T("lidar scan_rays", lambda: core.lidar.scan_rays(sc, o, d))
T("camera render", lambda: core.ma_cam.render(sc, m.front_pos, m.front_yaw))
pos, R = core.ma_cam.pose(m.front_pos, m.front_yaw)
dirs = core.ma_cam._dirs_cam @ R.T
org = np.broadcast_to(pos, dirs.shape)
T("prism.contains cam", lambda: core.scene_cache.prism.contains(org))
T("caster.cast cam", lambda: core.scene_cache.caster.cast(org, dirs, sc.surface, sc.boxes, core.scene_cache.prism))
T("observation()", lambda: (w._hm_cache.clear(), core.observation()))
print("lidar n", len(o), "boxes", None if sc.boxes is None else len(sc.boxes))
