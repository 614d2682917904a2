"""Kernel time of the bench push's second 128 steps (Taichi's kernel profiler): python split.py base|elastic|count
(elastic: the stress update without its return, for the cost split; count: the return map's branches counted, in
a copy of update_stress as it was before the spectral-projector path, instrumented with counters).
SPLIT_THREADS (1), SPLIT_CACHE (0: the offline cache off). Run from the repository root with
PYTHONPATH=.:docs/data/seventh; a worktree of another commit with its own root first on the path."""
import sys, time, os
import numpy as np
import taichi as ti
_init = ti.init
def init(**kw):
    kw["kernel_profiler"] = True
    kw["offline_cache"] = os.environ.get("SPLIT_CACHE", "0") == "1"
    return _init(**kw)
ti.init = init
var = sys.argv[1]
import soil_mpm.transfers as T
import soil_mpm.constitutive as C


@ti.func
def elastic_trial(sg, nC, dt, lam, G):
    """update_stress's elastic trial (Jaumann rate), symmetrised."""
    I3 = ti.Matrix.identity(ti.f32, 3)
    Dm = 0.5 * (nC + nC.transpose())
    Wm = 0.5 * (nC - nC.transpose())
    sg += dt * (lam * Dm.trace() * I3 + 2.0 * G * Dm + Wm @ sg - sg @ Wm)
    return 0.5 * (sg + sg.transpose())


if var == "elastic":
    @ti.func
    def us(sg, nC, dt, lam, G, model, sinphi, sinpsi, coh, tc):
        return elastic_trial(sg, nC, dt, lam, G)
    T.update_stress = us
from soil_mpm import runtime, piles
rt = runtime.init(threads=int(os.environ.get("SPLIT_THREADS", "1")))

if var == "count":
    from soil_mpm.constitutive import eigvals, eigvecs, sort3, sym_eig, mc_return, diag3, POLISH_GAP, MODEL_MC, dp_return_tensor
    CNT = None
    def mk():
        global CNT
        CNT = ti.field(ti.i64, 7)
    @ti.func
    def us(sg, nC, dt, lam, G, model, sinphi, sinpsi, coh, tc):
        I3 = ti.Matrix.identity(ti.f32, 3)
        sg = elastic_trial(sg, nC, dt, lam, G)
        tanphi = sinphi / ti.sqrt(1.0 - sinphi * sinphi)
        den = ti.sqrt(9.0 + 12.0 * tanphi * tanphi)
        I1 = sg.trace()
        dev = sg - I1 / 3.0 * I3
        sj = ti.sqrt(0.5 * (dev * dev).sum())
        surely_elastic = sj + tanphi / den * I1 - 3.0 * coh / den < 0.0
        ti.atomic_add(CNT[0], 1)
        if surely_elastic:
            pass
        else:
            ti.atomic_add(CNT[1], 1)
            ev = eigvals(sg)
            kk = (1.0 + sinphi) / (1.0 - sinphi)
            fy = kk * ev[0] - ev[2] - 2.0 * coh * ti.sqrt(kk)
            if fy > 1e-6 * (ti.abs(ev[0]) + ti.abs(ev[2]) + coh):
                ti.atomic_add(CNT[2], 1)
                r0 = mc_return(ev, lam, G, sinphi, sinpsi, coh)
                if r0[0] == r0[2]:
                    ti.atomic_add(CNT[3], 1)
                    sg = r0[0] * I3
                else:
                    if r0[1] == ev[1]:
                        ti.atomic_add(CNT[5], 1)
                    else:
                        ti.atomic_add(CNT[6], 1)
                    Q = eigvecs(sg, ev)
                    wv = r0
                    gap = ti.min(ev[0] - ev[1], ev[1] - ev[2])
                    if gap <= POLISH_GAP * (ti.abs(ev[0]) + ti.abs(ev[2]) + coh):
                        ti.atomic_add(CNT[4], 1)
                        wp, V = sym_eig(Q.transpose() @ sg @ Q, 1)
                        Q = Q @ V
                        wp, Q = sort3(wp, Q)
                        wv = mc_return(wp, lam, G, sinphi, sinpsi, coh)
                    sg = Q @ diag3(wv) @ Q.transpose()
        return sg
    T.update_stress = us

if var == 'count': mk()
from push_snapshot import start_push, push_step
s, quat, vel = start_push(int(os.environ.get("SPLIT_THREADS", "1")))
for i in range(128):
    push_step(s, quat, vel)
ti.sync(); ti.profiler.clear_kernel_profiler_info()
subs = 0; act = []
t0 = time.perf_counter()
for i in range(128):
    r = push_step(s, quat, vel); subs += r.substeps
    act.append(s.active_count())
wall = time.perf_counter() - t0
ti.sync()
from taichi.profiler.kernel_profiler import get_default_kernel_profiler
kp_ = get_default_kernel_profiler(); kp_._update_records() if hasattr(kp_, "_update_records") else None
tot = {}
for r in kp_._traced_records:
    tot[r.name] = tot.get(r.name, 0.0) + r.kernel_time
a = float(np.mean(act))
ks = sum(v for k, v in tot.items() if k.startswith("k_substep")) 
kp = sum(v for k, v in tot.items() if k.startswith("k_p2g"))
print(var, "wall", round(wall, 3), "subs", subs, "active", round(a), "substep ms", round(ks, 1), "p2g ms", round(kp, 1),
      "ns/particle-substep (substep+p2g)", round(1e6 * (ks + kp) / (a * subs), 1), "all kernels ms", round(sum(tot.values()), 1))

if var == "count": print("total, not-pretest, yield, apex, polish, main, edge", CNT.to_numpy())
