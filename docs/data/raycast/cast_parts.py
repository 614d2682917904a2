"""Microbenchmarks of the MA camera's cast and its host work after 100 ALC control steps: LHD_TI_THREADS=1 .venv/bin/python docs/data/raycast/cast_parts.py"""
import time, numpy as np
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.bench import _run_env
from lhd_taichi import raycast
env = MuckingEnv(load_env_config("env"), seed=0)
env.reset_pile(pile_shape="convex", seed=0)
_run_env(env, 0, 100, False, 0)
core = env.core; w = env.world; m = core.last_m
sc = core.scene(with_vehicle=True)
def T(name, f, n=300):
    f()
    t0 = time.perf_counter()
    for _ in range(n): f()
    print(f"{name:28s} {1e6*(time.perf_counter()-t0)/n:8.1f} us")
pos, R = core.ma_cam.pose(m.front_pos, m.front_yaw)
T("pose", lambda: core.ma_cam.pose(m.front_pos, m.front_yaw))
T("dirs matmul", lambda: core.ma_cam._dirs_cam @ R.T)
dirs = core.ma_cam._dirs_cam @ R.T
org = np.broadcast_to(pos, dirs.shape)
c = core.scene_cache.caster; pr = core.scene_cache.prism; s = sc.surface
T("prism.contains", lambda: pr.contains(org))
n = 2304
rays, out = c._buf[n]
def fill():
    rays[:, :3] = np.reshape(org, (n, 3)); rays[:, 3:] = np.reshape(dirs, (n, 3))
T("fill rays", fill)
bx = sc.boxes
k = c._k
T("kernel", lambda: k(rays, s.h, s.hc, s.xs, s.ys, bx, len(bx), s.hmax, pr.planes, len(pr.planes), pr.x0, pr.x1, out))
T("kernel no boxes", lambda: k(rays, s.h, s.hc, s.xs, s.ys, bx, 0, s.hmax, pr.planes, len(pr.planes), pr.x0, pr.x1, out))
T("where", lambda: np.where(out >= raycast.NO_HIT, np.float32(np.inf), out).reshape(36, 64))
t = c.cast(org, dirs, s, bx, pr)
T("encode", lambda: core.ma_cam.encode(t))
T("Heightfield", lambda: raycast.Heightfield(s.h, s.xs, s.ys))
boxes = w.vehicle_boxes(0)
T("boxes_array", lambda: raycast.boxes_array(boxes, exclude_point=pos))
T("world.heightmap cached", lambda: w.heightmap(0))
