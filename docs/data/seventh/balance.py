"""Work balance of the two contiguous P2G partitions in the bench push: per half of the active list, the share of
particles past the DP pre-test (eigvals) and yielding (approx: MC f >= -1e-3 |s|), sampled every 16 steps."""
import numpy as np
from soil_mpm import runtime, piles
rt = runtime.init(threads=1)
from soil_mpm.config import load_soil_config
from soil_mpm.solver import MPMSolver
from soil_mpm.tools import make_bucket
from lhd_common.drift import load_drift
cfg = load_soil_config(preset="train")
s = MPMSolver(1, 40000, cfg, load_drift())
piles.default_pile(s, 0, "convex"); s.set_tool_geometry(make_bucket())
yc, xe = s.pile_edge(0)
pos = np.array([[float(np.nanmin(xe)) - 0.4, 0.0, 0.08]]); quat = np.array([[0, 0, 0, 1.0]]); vel = np.array([[1.6, 0, 0]])
s.set_tool_state(pos, quat, vel); s.step(1/128)
sphi = np.sin(np.radians(50)); k = (1 + sphi) / (1 - sphi); coh = float(s.coh.to_numpy()[0])
tot = np.zeros((2, 3))
for i in range(256):
    s.set_tool_state(np.stack([s.tool_pose(0)[0]]), quat, vel); s.step(1/128)
    if i % 16 == 8:
        n = int(s.n_act.to_numpy()[0]); idx = s.alist.to_numpy()[0, :n]
        sig = s.sig.to_numpy()[0, idx].astype(float)
        ev = np.linalg.eigvalsh(sig)  # ascending
        f = k * ev[:, 2] - ev[:, 0] - 2 * coh * np.sqrt(k)
        yl = f > -1e-3 * (np.abs(ev[:, 2]) + np.abs(ev[:, 0]) + coh)
        for c in range(2):
            sl = slice(c * n // 2, (c + 1) * n // 2)
            tot[c] += [sl.stop - sl.start, yl[sl].sum(), 0]
        print(i, n, "yield share per half", round(yl[: n // 2].mean(), 3), round(yl[n // 2:].mean(), 3))
print("over the push: yielding per half", tot[:, 1] / tot[:, 0])
