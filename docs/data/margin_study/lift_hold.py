"""Leak test of a thinner contact shell: the tuned ALC digs (env_eval, seed 777, target y 0.5) until it exits, then the
boom lifts and the bucket curls fully (lift 1, tilt 1, no throttle) for argv[2] s; the bucket's mass every 0.5 s.
    python docs/data/margin_study/lift_hold.py MARGIN_CELLS SECONDS"""
import sys

import numpy as np

from soil_mpm import runtime

runtime.init(threads=1)
from lhd_taichi.alc import ALC, load_alc_config  # noqa: E402
from lhd_taichi.config import load_env_config  # noqa: E402
from lhd_taichi.envs import MuckingEnv  # noqa: E402

m, hold = float(sys.argv[1]), float(sys.argv[2])
cfg = load_env_config("env_eval", {"soil_overrides": {"tool": {"margin_cells": m}}})
env = MuckingEnv(cfg, seed=777)
env.reset_pile(pile_shape="convex", seed=777)
env.reset(seed=777, options={"target_y": 0.5})
alc = ALC(load_alc_config("configs/alc_tuned.yaml")).bind(env)
alc.reset(env.target_y)
t_exit = None
for k in range(int(48 / 0.0625)):
    a = alc.act(None)
    if alc.state == "exit" or (t_exit is not None):
        a = np.array([0.0, 1.0, 1.0, 0.0], np.float32)
    obs, r, te, tr, info = env.step(a)
    mm = env.unwrapped.measurements()
    if alc.state == "exit" and t_exit is None:
        t_exit = mm.t
        print(f"exit at t={mm.t:.2f} s with {mm.loaded_mass / 1e3:.2f} t")
    if t_exit is not None and k % 8 == 0:
        print(f"t={mm.t:5.1f} lift={mm.lift_frac:.2f} tilt={mm.tilt_frac:.2f} mass={mm.loaded_mass / 1e3:6.2f} t "
              f"tip_z={mm.bucket_tip[2]:.2f} m F={np.linalg.norm(mm.soil_force) / 1e3:5.0f} kN", flush=True)
    if te or tr or (t_exit is not None and mm.t > t_exit + hold):
        print("end", te, tr, f"t={mm.t:.2f}")
        break
