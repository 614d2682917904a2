"""Where the bench push's active particles are (every 16th step): in the tool's box, in the zone ring around it, outside
the zone (woken by the grid), with speed percentiles. Run from the repository root (eighth sitting, 24 Dec)."""
import sys, numpy as np
sys.path[:0] = [".", "docs/data/seventh"]
from push_snapshot import start_push, push_step
s, quat, vel = start_push(2)
rows = []
import os
acc=[]
for i in range(255):
    push_step(s, quat, vel)
    acc.append(s.active_count(0))
    if i % 16 == 15:
        n = s.particle_count(0); st = s.state.to_numpy()[0][:n]; x = s.x.to_numpy()[0][:n]; v = s.v.to_numpy()[0][:n]
        act = st == 0
        R = s.tR.to_numpy()[0]; tp = s.tpos.to_numpy()[0]; lo = s.t_llo.to_numpy()[0]; hi = s.t_lhi.to_numpy()[0]
        q = (x[act] - tp) @ R
        m = s.zone_margin
        inz = np.all((q >= lo - m) & (q <= hi + m), axis=1)
        intool = np.all((q >= lo) & (q <= hi), axis=1)
        sp = np.linalg.norm(v[act] - vel[0], axis=1)
        spa = np.linalg.norm(v[act], axis=1)
        out = ~inz
        rows.append((i, act.sum(), intool.sum(), (inz & ~intool).sum(), out.sum(),
                     np.percentile(spa[out], [25, 50, 90]).round(3) if out.any() else None,
                     np.percentile(sp[intool], [10, 50, 90]).round(3) if intool.any() else None))
for r in rows: print(r)
print("mean active", np.mean(acc)); print("margin", s.zone_margin, "tool box", lo, hi)
