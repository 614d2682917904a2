"""`.venv/bin/python docs/data/soil_probe/probe.py [preset]` (LHD_TI_ADVANCED_OPT=1: Taichi's extra IR passes).

Where the fused G2P + P2G's time goes, on a real active zone (1 thread): probe kernels that read the solver's
state and write scratch fields only (the state is unchanged, so every probe sees the same particles)."""
import sys, time
from pathlib import Path
import numpy as np
import taichi as ti
sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the checkout
from soil_mpm import piles, bench, runtime
runtime.init(threads=1)
from soil_mpm.config import load_soil_config
from soil_mpm.solver import MPMSolver
from soil_mpm.tools import make_bucket
from soil_mpm.constitutive import update_stress
from lhd_common.drift import load_drift

cfg = load_soil_config(preset=sys.argv[1] if len(sys.argv) > 1 else "train_fast")
s = MPMSolver(1, 40000, cfg, load_drift())
b = make_bucket(); s.set_tool_geometry(b)
piles.default_pile(s, 0, "convex")
bench._push(s, b, 1, 1.6, 1 / 128, 1.0)  # an active zone at the bucket after 1 s of digging
print("active", s.active_count(0))
P = s.x.shape[1]
xs = ti.Vector.field(3, ti.f32, shape=P); vs = ti.Vector.field(3, ti.f32, shape=P)
Cs = ti.Matrix.field(3, 3, ti.f32, shape=P); sgs = ti.Matrix.field(3, 3, ti.f32, shape=P)

@ti.func
def gather(p):
    xp = s.x[0, p]
    base, fx, w = s._weights(xp)
    nv = ti.Vector([0.0, 0.0, 0.0]); nC = ti.Matrix.zero(ti.f32, 3, 3)
    for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
        offs = ti.Vector([i, j, k]); dpos = offs.cast(ti.f32) - fx
        wt = w[i][0] * w[j][1] * w[k][2]
        gvv = s.gv[0, base + offs]
        nv += wt * gvv
        nC += 4.0 * s.inv_dx * wt * gvv.outer_product(dpos)
    return nv, nC

@ti.kernel
def k_gather(dt: ti.f32):
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        p = s.alist[0, k]
        nv, nC = gather(p)
        vs[p] = nv; Cs[p] = nC

@ti.kernel
def k_stress(dt: ti.f32):
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        p = s.alist[0, k]
        sgs[p] = update_stress(s.sig[0, p], s.C[0, p], dt, s.lam[0], s.mu[0], s.model[0], s.mcc[0],
                               s.coh[0], s.tcut[0])

@ti.kernel
def k_scatter(dt: ti.f32):
    # the solver's own P2G scatter into its grid copy 0 (the probe steps no further, so the grid it leaves is moot)
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        s._scatter(0, 0, s.alist[0, k], dt, s.rho[0] * s.p_vol, 1 << 29)


@ti.kernel
def k_touch(dt: ti.f32):
    ti.loop_config(serialize=True)
    for k in range(s.n_act[0]):
        p = s.alist[0, k]
        xs[p] = s.x[0, p] + dt * s.v[0, p]

dt = 0.00375
for name, k in (("touch (read x, v; write x)", k_touch), ("gather (27 nodes)", k_gather),
                ("stress update", k_stress), ("scatter (27 nodes, the solver's)", k_scatter)):
    k(dt); ts = []
    for _ in range(60):
        t = time.perf_counter(); k(dt); ti.sync(); ts.append(time.perf_counter() - t)
    n = s.active_count(0)
    print(f"{name:28s} min {1e6 * min(ts):8.1f} us  median {1e6 * np.median(ts):8.1f} us  = {1e9 * min(ts) / n:6.1f} ns/particle")
