"""Constitutive model of the muck: hypoelastic (Jaumann rate) with a Mohr–Coulomb or
Drucker–Prager return map and a tension cut-off. Taichi functions only; the solver calls
`update_stress` per particle and knows nothing of the yield surfaces.

Stress is Cauchy, tension positive. Formulation and references: docs/soil_mpm.md.
"""
import taichi as ti

from .linalg3 import eigvals, eigvecs, sort3, sym_eig

MODEL_MC, MODEL_DP = 0, 1
#: relative principal-stress gap below which the eigenvectors are polished (see update_stress)
POLISH_GAP = 1e-2
#: relative gap above which a return's stress is rebuilt from spectral projectors instead of eigenvectors
#: (13 % cheaper a stress update on the bench's push: docs/soil_mpm.md, "Speed design")
PROJ_GAP = 5e-2


@ti.func
def mc_return(s, lam, G, sinphi, sinpsi, coh):
    """Mohr–Coulomb return of sorted principal stresses s (s0 >= s1 >= s2, tension +),
    closed form after Clausen et al. (2006), non-associated (potential angle psi)."""
    k = (1.0 + sinphi) / (1.0 - sinphi)
    mm = (1.0 + sinpsi) / (1.0 - sinpsi)
    sc = 2.0 * coh * ti.sqrt(k)
    apex = sc / (k - 1.0)
    f = k * s[0] - s[2] - sc
    out = s
    if f > 0:
        l2g = lam + 2.0 * G
        D = ti.Matrix([[l2g, lam, lam], [lam, l2g, lam], [lam, lam, l2g]])
        a1 = ti.Vector([k, 0.0, -1.0])
        b1 = ti.Vector([mm, 0.0, -1.0])
        rp1 = D @ b1 / a1.dot(D @ b1)
        sp = s - f * rp1
        if sp[0] >= sp[1] and sp[1] >= sp[2]:
            out = sp
        else:
            sa = ti.Vector([apex, apex, apex])
            t = 0.0
            ldir = ti.Vector([1.0, 1.0, k])
            if sp[1] > sp[0]:
                # edge s0 = s1 (triaxial compression)
                a2 = ti.Vector([0.0, k, -1.0])
                b2 = ti.Vector([0.0, mm, -1.0])
                rp2 = D @ b2 / a2.dot(D @ b2)
                nn = rp1.cross(rp2)
                ldir = ti.Vector([1.0, 1.0, k])
                t = nn.dot(s - sa) / nn.dot(ldir)
            else:
                # edge s1 = s2 (triaxial extension)
                a3 = ti.Vector([k, -1.0, 0.0])
                b3 = ti.Vector([mm, -1.0, 0.0])
                rp3 = D @ b3 / a3.dot(D @ b3)
                nn = rp1.cross(rp3)
                ldir = ti.Vector([1.0, k, k])
                t = nn.dot(s - sa) / nn.dot(ldir)
            if t < 0:
                out = sa + t * ldir
            else:
                out = sa
    return out


@ti.func
def dp_return_tensor(sg, lam, G, sinphi, sinpsi, coh):
    """Drucker–Prager cone through the Mohr–Coulomb compression meridian (tension +),
    non-associated (cone angle from psi), radial return on the full tensor."""
    K = lam + 2.0 * G / 3.0
    al = 2.0 * sinphi / (ti.sqrt(3.0) * (3.0 - sinphi))
    alp = 2.0 * sinpsi / (ti.sqrt(3.0) * (3.0 - sinpsi))
    cosphi = ti.sqrt(1.0 - sinphi * sinphi)
    kc = 6.0 * coh * cosphi / (ti.sqrt(3.0) * (3.0 - sinphi))
    I3 = ti.Matrix.identity(ti.f32, 3)
    I1 = sg.trace()
    dev = sg - I1 / 3.0 * I3
    sj = ti.sqrt(0.5 * (dev * dev).sum())
    f = sj + al * I1 - kc
    out = sg
    if f > 0:
        dl = f / (G + 9.0 * K * al * alp)
        sj_new = sj - G * dl
        I1_new = I1 - 9.0 * K * alp * dl
        if sj_new <= 0 or sj < 1e-12:
            out = kc / (3.0 * al) * I3
        else:
            out = dev * (sj_new / sj) + I1_new / 3.0 * I3
    return out


@ti.func
def diag3(w):
    return ti.Matrix([[w[0], 0.0, 0.0], [0.0, w[1], 0.0], [0.0, 0.0, w[2]]])


@ti.func
def update_stress(sg, nC, dt, lam, G, model, sinphi, sinpsi, coh, tc):
    """One substep of the stress of a particle with velocity gradient nC: elastic trial
    (Jaumann rate), then the return map of `model` (MODEL_MC / MODEL_DP) with friction
    sin(phi), dilatancy sin(psi), cohesion coh and tension cut-off tc (< 0: the MC apex)."""
    I3 = ti.Matrix.identity(ti.f32, 3)
    Dm = 0.5 * (nC + nC.transpose())
    Wm = 0.5 * (nC - nC.transpose())
    sg += dt * (lam * Dm.trace() * I3 + 2.0 * G * Dm + Wm @ sg - sg @ Wm)
    sg = 0.5 * (sg + sg.transpose())
    # cheap pre-test: inside the Drucker-Prager cone inscribed in Mohr-Coulomb (and below the
    # cut-off) means elastic; only the rest pays for eigenvalues
    tanphi = sinphi / ti.sqrt(1.0 - sinphi * sinphi)
    den = ti.sqrt(9.0 + 12.0 * tanphi * tanphi)
    I1 = sg.trace()
    dev = sg - I1 / 3.0 * I3
    sj = ti.sqrt(0.5 * (dev * dev).sum())
    surely_elastic = sj + tanphi / den * I1 - 3.0 * coh / den < 0.0
    if tc >= 0 and I1 / 3.0 + 2.0 * sj / ti.sqrt(3.0) > tc:
        surely_elastic = False
    if surely_elastic:
        pass
    elif model == MODEL_MC:
        # exact yield test on closed-form principal stresses; only plastic particles pay for
        # the eigenvectors and the return
        ev = eigvals(sg)
        kk = (1.0 + sinphi) / (1.0 - sinphi)
        fy = kk * ev[0] - ev[2] - 2.0 * coh * ti.sqrt(kk)
        if fy > 1e-6 * (ti.abs(ev[0]) + ti.abs(ev[2]) + coh) or (tc >= 0 and ev[0] > tc):
            r0 = mc_return(ev, lam, G, sinphi, sinpsi, coh)
            if r0[0] == r0[2]:
                # apex return: isotropic result, no eigenvectors needed
                sg = ti.min(r0[0], tc if tc >= 0 else r0[0]) * I3
            else:
                wv = r0
                scale = ti.abs(ev[0]) + ti.abs(ev[2]) + coh
                g01 = ev[0] - ev[1]
                g12 = ev[1] - ev[2]
                # well separated principal stresses: the spectral projectors below, no eigenvectors
                projectors = ti.min(g01, g12) > PROJ_GAP * scale
                Q = I3
                if not projectors:
                    # closed-form eigenvectors; where two principal stresses are close (their
                    # directions then carry an f32 error of order eps |sigma| / gap) they are
                    # polished by one Jacobi sweep on Q^T sigma Q and the return redone on the
                    # polished values.
                    Q = eigvecs(sg, ev)
                    if ti.min(g01, g12) <= POLISH_GAP * scale:
                        wp, V = sym_eig(Q.transpose() @ sg @ Q, 1)
                        Q = Q @ V
                        wp, Q = sort3(wp, Q)
                        wv = mc_return(wp, lam, G, sinphi, sinpsi, coh)
                if tc >= 0:
                    wv = ti.min(wv, tc)
                if projectors:
                    # sigma = w1 I + (w0 - w1) P0 + (w2 - w1) P2, P0 = (s - e1)(s - e2) / ((e0 - e1)(e0 - e2)), P2
                    # likewise (their f32 error is of order eps (scale / gap)^2, below 3e-5 of the scale here)
                    A2 = sg @ sg
                    g02 = ev[0] - ev[2]
                    P0 = (A2 - (ev[1] + ev[2]) * sg + (ev[1] * ev[2]) * I3) * (1.0 / (g01 * g02))
                    P2 = (A2 - (ev[0] + ev[1]) * sg + (ev[0] * ev[1]) * I3) * (1.0 / (g02 * g12))
                    sg = wv[1] * I3 + (wv[0] - wv[1]) * P0 + (wv[2] - wv[1]) * P2
                else:
                    sg = Q @ diag3(wv) @ Q.transpose()
    else:
        sg = dp_return_tensor(sg, lam, G, sinphi, sinpsi, coh)
        if tc >= 0:
            ev = eigvals(sg)
            if ev[0] > tc:
                wv, Q = sym_eig(sg)
                wv = ti.min(wv, tc)
                sg = Q @ diag3(wv) @ Q.transpose()
    return sg
