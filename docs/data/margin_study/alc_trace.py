"""One tuned-ALC loading (env_eval, seed 777, target y 0.5) with tool.margin_cells = argv[1], printed every 0.25 s for argv[2] s:
    python docs/data/margin_study/alc_trace.py 0.25 10"""
import sys, numpy as np
from soil_mpm import runtime
runtime.init(threads=1)
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.alc import ALC, ALCConfig
import yaml
m = float(sys.argv[1])
cfg = load_env_config("env_eval", {"soil_overrides": {"tool": {"margin_cells": m}, "pile": {"settle_time": 1.5, "rest_time": 0.5}}})
env = MuckingEnv(cfg, seed=777); env.reset_pile(pile_shape="convex", seed=777)
env.reset(seed=777, options={"target_y": 0.5})
from lhd_taichi.alc import load_alc_config
alc = ALC(load_alc_config("configs/alc_tuned.yaml")).bind(env); alc.reset(env.target_y)
for k in range(int(float(sys.argv[2]) / 0.0625)):
    a = alc.act(None)
    obs, r, te, tr, info = env.step(a)
    mm = env.unwrapped.measurements()
    if k % 4 == 0 or te or tr:
        print(f"t={mm.t:5.1f} st={alc.state} lift={mm.lift_frac:.2f} tilt={mm.tilt_frac:.2f} mass={mm.loaded_mass/1e3:5.1f}t F={np.linalg.norm(mm.soil_force)/1e3:6.0f}kN Fz={mm.soil_force[2]/1e3:6.0f} v={mm.ground_speed:.2f} cylv={mm.cyl_vel[0]:.3f},{mm.cyl_vel[1]:.3f} act={np.round(a,2)} slip={mm.wheel_slip:.2f}")
    if te or tr:
        print("END", te, tr); break
