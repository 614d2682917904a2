"""One env's CPU time a control step (docs/data/bench_23dec/serial_loops.sh); LHD_TI_SERIAL_LOOPS picks the schedule."""
import time, json, os, numpy as np
from soil_mpm import runtime
runtime.init(threads=1)
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.alc import ALC
cfg = load_env_config("env", {})
env = MuckingEnv(cfg, seed=0); env.reset_pile(pile_shape="convex", seed=0)
env.reset(seed=0, options={"target_y": 0.0})
alc = ALC().bind(env); alc.reset(env.target_y)
for k in range(64):
    env.step(alc.act(None))
c0, t0 = time.process_time(), time.perf_counter()
for k in range(96):
    obs, r, te, tr, info = env.step(alc.act(None))
    if te or tr:
        env.reset(); alc.reset(env.target_y)
c, w = time.process_time() - c0, time.perf_counter() - t0
print(json.dumps({"serial": os.environ.get("LHD_TI_SERIAL_LOOPS"), "cpu_ms_per_step": round(1e3 * c / 96, 2), "wall_ms_per_step": round(1e3 * w / 96, 2),
                  "loaded": round(env.world.loaded_mass(0), 1)}))
