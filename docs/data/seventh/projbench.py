"""update_stress with spectral projectors for well-separated eigenvalues vs the current one: cost and difference."""
import time, numpy as np, taichi as ti
from soil_mpm.constitutive import update_stress, eigvals, eigvecs, mc_return, diag3, sym_eig, sort3, POLISH_GAP
from push_snapshot import snapshot
s = snapshot(200)
n = int(s.n_act.to_numpy()[0]); idx = s.alist.to_numpy()[0, :n]
sig = s.sig.to_numpy()[0, idx]; C = s.C.to_numpy()[0, idx]
print("active", n)
N = n
fs = ti.Matrix.field(3, 3, ti.f32, shape=N); fc = ti.Matrix.field(3, 3, ti.f32, shape=N)
o1 = ti.Matrix.field(3, 3, ti.f32, shape=N); o2 = ti.Matrix.field(3, 3, ti.f32, shape=N)
fs.from_numpy(sig.astype(np.float32)); fc.from_numpy(C.astype(np.float32))
lam = float(s.lam.to_numpy()[0]); mu = float(s.mu.to_numpy()[0]); sphi = float(s.sinphi.to_numpy()[0]); coh = float(s.coh.to_numpy()[0])
dt = 0.0058
PROJ_GAP = 0.05
@ti.func
def us_proj(sg, nC, dt, lam, G, sinphi, sinpsi, coh):
    I3 = ti.Matrix.identity(ti.f32, 3)
    Dm = 0.5 * (nC + nC.transpose()); Wm = 0.5 * (nC - nC.transpose())
    sg += dt * (lam * Dm.trace() * I3 + 2.0 * G * Dm + Wm @ sg - sg @ Wm)
    sg = 0.5 * (sg + sg.transpose())
    tanphi = sinphi / ti.sqrt(1.0 - sinphi * sinphi)
    den = ti.sqrt(9.0 + 12.0 * tanphi * tanphi)
    I1 = sg.trace(); dev = sg - I1 / 3.0 * I3; sj = ti.sqrt(0.5 * (dev * dev).sum())
    if not (sj + tanphi / den * I1 - 3.0 * coh / den < 0.0):
        ev = eigvals(sg)
        kk = (1.0 + sinphi) / (1.0 - sinphi)
        fy = kk * ev[0] - ev[2] - 2.0 * coh * ti.sqrt(kk)
        if fy > 1e-6 * (ti.abs(ev[0]) + ti.abs(ev[2]) + coh):
            r0 = mc_return(ev, lam, G, sinphi, sinpsi, coh)
            if r0[0] == r0[2]:
                sg = r0[0] * I3
            else:
                sc = ti.abs(ev[0]) + ti.abs(ev[2]) + coh
                g01 = ev[0] - ev[1]; g12 = ev[1] - ev[2]; g02 = ev[0] - ev[2]
                if ti.min(g01, g12) > PROJ_GAP * sc:
                    A2 = sg @ sg
                    P0 = (A2 - (ev[1] + ev[2]) * sg + (ev[1] * ev[2]) * I3) / (g01 * g02)
                    P2 = (A2 - (ev[0] + ev[1]) * sg + (ev[0] * ev[1]) * I3) / (g02 * g12)
                    sg = r0[1] * I3 + (r0[0] - r0[1]) * P0 + (r0[2] - r0[1]) * P2
                    sg = 0.5 * (sg + sg.transpose())
                else:
                    Q = eigvecs(sg, ev); wv = r0
                    gap = ti.min(g01, g12)
                    if gap <= POLISH_GAP * sc:
                        wp, V = sym_eig(Q.transpose() @ sg @ Q, 1)
                        Q = Q @ V; wp, Q = sort3(wp, Q); wv = mc_return(wp, lam, G, sinphi, sinpsi, coh)
                    sg = Q @ diag3(wv) @ Q.transpose()
    return sg
@ti.kernel
def full():
    ti.loop_config(serialize=True)
    for p in range(N):
        o1[p] = update_stress(fs[p], fc[p], dt, lam, mu, 0, sphi, 0.0, coh, -1.0)
@ti.kernel
def proj():
    ti.loop_config(serialize=True)
    for p in range(N):
        o2[p] = us_proj(fs[p], fc[p], dt, lam, mu, sphi, 0.0, coh)
for r in range(3):
    for name, k in [("current", full), ("projectors", proj)]:
        k(); ti.sync(); t0 = time.perf_counter()
        for _ in range(100): k()
        ti.sync(); print(f"{name:12s} {1e9*(time.perf_counter()-t0)/100/N:6.1f} ns/particle")
a, b = o1.to_numpy().astype(float), o2.to_numpy().astype(float)
sc = np.abs(a).max(axis=(1, 2)) + coh
d = np.abs(a - b).max(axis=(1, 2)) / sc
print("max rel diff", d.max(), "99.9 %", np.quantile(d, 0.999), "changed", np.mean(d > 0))
