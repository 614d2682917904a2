"""Isolated cost of update_stress on the active particles' (sigma, C) of the bench push after 1 s (one thread)."""
import time, numpy as np, taichi as ti
from soil_mpm.constitutive import update_stress, eigvals, eigvecs, mc_return, diag3
from push_snapshot import snapshot
s = snapshot(128)
n = int(s.n_act.to_numpy()[0]); idx = s.alist.to_numpy()[0, :n]
sig = s.sig.to_numpy()[0, idx]; C = s.C.to_numpy()[0, idx]
print("active", n)
N = n
fs = ti.Matrix.field(3, 3, ti.f32, shape=N); fc = ti.Matrix.field(3, 3, ti.f32, shape=N); out = ti.Matrix.field(3, 3, ti.f32, shape=N)
fs.from_numpy(sig.astype(np.float32)); fc.from_numpy(C.astype(np.float32))
lam = float(s.lam.to_numpy()[0]); mu = float(s.mu.to_numpy()[0]); sphi = float(s.sinphi.to_numpy()[0]); coh = float(s.coh.to_numpy()[0])
dt = 0.0058
@ti.kernel
def full():
    ti.loop_config(serialize=True)
    for p in range(N):
        out[p] = update_stress(fs[p], fc[p], dt, lam, mu, 0, sphi, 0.0, coh, -1.0)
@ti.kernel
def trial():
    ti.loop_config(serialize=True)
    for p in range(N):
        sg = fs[p]; nC = fc[p]
        I3 = ti.Matrix.identity(ti.f32, 3)
        Dm = 0.5 * (nC + nC.transpose()); Wm = 0.5 * (nC - nC.transpose())
        sg += dt * (lam * Dm.trace() * I3 + 2.0 * mu * Dm + Wm @ sg - sg @ Wm)
        out[p] = 0.5 * (sg + sg.transpose())
@ti.kernel
def eig_only():
    ti.loop_config(serialize=True)
    for p in range(N):
        sg = fs[p]
        ev = eigvals(sg)
        out[p] = diag3(ev)
@ti.kernel
def eig_vecs():
    ti.loop_config(serialize=True)
    for p in range(N):
        sg = fs[p]
        ev = eigvals(sg)
        Q = eigvecs(sg, ev)
        out[p] = Q
@ti.kernel
def recon():
    ti.loop_config(serialize=True)
    for p in range(N):
        Q = fs[p]; w = ti.Vector([Q[0, 0], Q[1, 1], Q[2, 2]])
        out[p] = Q @ diag3(w) @ Q.transpose()
for name, k in [("full", full), ("trial", trial), ("eigvals(all)", eig_only), ("eigvals+eigvecs(all)", eig_vecs), ("Q diag Q^T(all)", recon)]:
    k(); ti.sync()
    t0 = time.perf_counter()
    for _ in range(50): k()
    ti.sync()
    print(f"{name:24s} {1e9*(time.perf_counter()-t0)/50/N:6.1f} ns/particle")
