"""Isolated costs inside G2P on the active particles 1 s into the bench push (one thread; the state is not changed:
results go to scratch fields). The figures in docs/soil_mpm.md were taken before the merge test compared squared
norms; this copy follows the solver of the sitting's end."""
import time, numpy as np, taichi as ti
from push_snapshot import snapshot
s = snapshot(128)
n = int(s.n_act.to_numpy()[0]); print("active", n)
outv = ti.Vector.field(3, ti.f32, shape=40000); outC = ti.Matrix.field(3, 3, ti.f32, shape=40000); outi = ti.field(ti.i32, shape=40000)
@ti.kernel
def k_gather(sv: ti.template()):
    ti.loop_config(serialize=True)
    for k in range(sv.n_act[0]):
        p = sv.alist[0, k]
        xp = sv.x[0, p]
        base, fx, w = sv._weights(xp)
        nv = ti.Vector([0.0, 0.0, 0.0]); s0 = ti.Vector([0.0, 0.0, 0.0]); s1 = ti.Vector([0.0, 0.0, 0.0]); s2 = ti.Vector([0.0, 0.0, 0.0])
        for i in ti.static(range(3)):
            vi = ti.Vector([0.0, 0.0, 0.0])
            for j in ti.static(range(3)):
                wij = w[i][0] * w[j][1]
                wv0 = wij * w[0][2] * sv.gv[0, base + ti.Vector([i, j, 0])]
                wv1 = wij * w[1][2] * sv.gv[0, base + ti.Vector([i, j, 1])]
                wv2 = wij * w[2][2] * sv.gv[0, base + ti.Vector([i, j, 2])]
                vij = wv0 + wv1 + wv2
                s2 += wv1 + 2.0 * wv2
                if ti.static(j == 1): s1 += vij
                if ti.static(j == 2): s1 += 2.0 * vij
                vi += vij
            if ti.static(i == 1): s0 += vi
            if ti.static(i == 2): s0 += 2.0 * vi
            nv += vi
        outv[k] = nv
        outC[k] = (4.0 * sv.inv_dx) * (ti.Matrix.cols([s0, s1, s2]) - nv.outer_product(fx))
@ti.kernel
def k_rest(sv: ti.template()):
    # what _g2p does besides the gather and the stress update, on the gathered values
    ti.loop_config(serialize=True)
    for k in range(sv.n_act[0]):
        p = sv.alist[0, k]
        xp = sv.x[0, p]; nv = outv[k]; nC = outC[k]; dt = 0.0058
        coh = sv.coh[0]
        if sv.tool_on[0] and sv.has_edge[None]:
            if sv._edge_dist2(0, xp) < sv.edge_band * sv.edge_band:
                coh *= sv.pen_scale[0]
        Jp = sv.J[0, p]
        Jn = Jp * (ti.Matrix.identity(ti.f32, 3) + dt * nC).determinant()
        sg = sv.sig[0, p]
        xn = xp + dt * nv
        bad = sv._nonfinite3(xn) + sv._nonfinite3(nv) + sv._nonfinite3(sg @ ti.Vector([1.0, 1.0, 1.0]))
        r = 0
        if bad > 0: r = 1
        elif sv._outside(xn): r = 2
        else:
            near = sv._in_zone(0, xn)
            if (not near) and nv.norm_sqr() < sv.v_sleep ** 2 and nC.norm_sqr() * sv.dx ** 2 < sv.v_sleep ** 2: r = 3
        outi[k] = r + ti.cast(Jn * coh, ti.i32)
@ti.kernel
def k_touch(sv: ti.template()):
    # loads and stores of a particle's state (x, v, C, sig, J) only
    ti.loop_config(serialize=True)
    for k in range(sv.n_act[0]):
        p = sv.alist[0, k]
        outv[k] = sv.x[0, p] + sv.v[0, p]
        outC[k] = sv.C[0, p] + sv.sig[0, p] * sv.J[0, p]
for name, kk in [("gather (weights + 27 nodes)", k_gather), ("rest (J, tests, zone)", k_rest), ("state loads/stores", k_touch)]:
    kk(s); ti.sync(); t0 = time.perf_counter()
    for _ in range(50): kk(s)
    ti.sync(); print(f"{name:30s} {1e9*(time.perf_counter()-t0)/50/n:6.1f} ns/particle")
