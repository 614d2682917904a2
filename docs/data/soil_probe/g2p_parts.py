"""`.venv/bin/python docs/data/soil_probe/g2p_parts.py`: where a G2P's time goes in situ (18 Dec): the solver's own
`_g2p` on a real active zone (1 s of `lhd bench soil`'s push on train_fast; the particle state restored between
timed calls), against its gather and its stress update (probe kernels writing scratch fields). One thread."""
import sys, time
import numpy as np
import taichi as ti
from pathlib import Path
sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the checkout
from soil_mpm import piles, bench, runtime
runtime.init(threads=1)
from soil_mpm.config import load_soil_config
from soil_mpm.solver import MPMSolver
from soil_mpm.tools import make_bucket
from soil_mpm.constitutive import update_stress
from lhd_common.drift import load_drift
cfg = load_soil_config(preset="train_fast")
s = MPMSolver(1, 40000, cfg, load_drift())
b = make_bucket(); s.set_tool_geometry(b)
piles.default_pile(s, 0, "convex")
bench._push(s, b, 1, 1.6, 1 / 128, 1.0)
n = s.active_count(0); print("active", n)
P = s.x.shape[1]
fields = [s.x, s.v, s.C, s.sig, s.J, s.state, s.calm]
saved = [f.to_numpy() for f in fields]
def restore():
    for f, a in zip(fields, saved): f.from_numpy(a)
sgs = ti.Matrix.field(3, 3, ti.f32, shape=P); vs = ti.Vector.field(3, ti.f32, shape=P); Cs = ti.Matrix.field(3, 3, ti.f32, shape=P)

@ti.kernel
def k_g2p(dt: ti.f32):
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        s._g2p(0, s.alist[0, k], dt, 1)

@ti.kernel
def k_gather(dt: ti.f32):
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        p = s.alist[0, k]
        xp = s.x[0, p]
        base, fx, w = s._weights(xp)
        nv = ti.Vector([0.0, 0.0, 0.0]); nC = ti.Matrix.zero(ti.f32, 3, 3)
        for i, j, kk in ti.static(ti.ndrange(3, 3, 3)):
            offs = ti.Vector([i, j, kk]); dpos = offs.cast(ti.f32) - fx
            wt = w[i][0] * w[j][1] * w[kk][2]
            gvv = s.gv[0, base + offs]
            nv += wt * gvv
            nC += 4.0 * s.inv_dx * wt * gvv.outer_product(dpos)
        vs[p] = nv; Cs[p] = nC

@ti.kernel
def k_stress_real(dt: ti.f32):
    # the stress update with the velocity gradient the gather just produced (Cs), as _g2p does
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        p = s.alist[0, k]
        sgs[p] = update_stress(s.sig[0, p], Cs[p], dt, s.lam[0], s.mu[0], s.model[0], s.mcc[0],
                               s.coh[0], s.tcut[0])

dt = 0.003745
def timeit(name, k, reps=40, rest=False):
    k(dt); ts = []
    for _ in range(reps):
        if rest: restore()
        t = time.perf_counter(); k(dt); ts.append(time.perf_counter() - t)
    print(f"{name:30s} min {1e6 * min(ts):8.1f} us  median {1e6 * np.median(ts):8.1f} us = {1e9 * min(ts) / n:6.1f} ns/particle")
timeit("real _g2p (state restored)", k_g2p, rest=True)
restore()
timeit("gather", k_gather)
timeit("stress (with gathered C)", k_stress_real)
