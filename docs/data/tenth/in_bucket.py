"""The share of a loading dig's active particles inside the bucket's hull (train preset, the bench env's ALC dig; output in
in_bucket.txt). Run from the repository root with the venv's python."""
import numpy as np
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.alc import ALC
from soil_mpm.zone import ACTIVE
cfg = load_env_config("env", {"preset": "train"})
env = MuckingEnv(cfg, seed=0)
env.reset_pile(pile_shape="convex", seed=0)
env.reset(seed=0, options={"target_y": 0.0})
alc = ALC().bind(env); alc.reset(env.target_y)
w = env.world; s = w.soil
rows=[]
for k in range(160):
    obs, r, te, tr, info = env.step(alc.act(None))
    if te or tr:
        print("end at", k); env.reset(); alc.reset(env.target_y)
    if k >= 64 and k % 8 == 0:
        n = s.n_part[0]
        st = s.state.to_numpy()[0, :n]
        act = st == ACTIVE
        inb = w._bucket_mask(0)
        rows.append((k, act.sum(), (act & inb[:n]).sum(), inb.sum()))
        print(rows[-1], flush=True)
a = np.array(rows); print("mean active", a[:,1].mean(), "in bucket & active", a[:,2].mean(), "frac", a[:,2].sum()/a[:,1].sum())
