"""Constitutive model of the muck: hypoelastic (Jaumann rate) with a Mohr–Coulomb or
Drucker–Prager return map and a tension cut-off. Taichi functions only; the solver calls
`update_stress` per particle and knows nothing of the yield surfaces.

Stress is Cauchy, tension positive. Formulation and references: docs/soil_mpm.md.
"""
import math

import numpy as np
import taichi as ti

from .linalg3 import eigvals, eigvecs, sort3, sym_eig

MODEL_MC, MODEL_DP = 0, 1
#: relative principal-stress gap below which the eigenvectors are polished (see update_stress)
POLISH_GAP = 1e-2
#: relative gap above which a return's stress is rebuilt from spectral projectors instead of eigenvectors
#: (13 % cheaper a stress update on the bench's push: docs/soil_mpm.md, "Speed design")
PROJ_GAP = 5e-2


#: The return maps' constants of a material (`material_constants`): one vector per environment, so that a
#: particle's update does no division or root that depends on the material alone (they were a tenth of a plastic
#: particle's update). Indices:
MC_SINPHI, MC_SINPSI, MC_DP_A, MC_DP_B, MC_K, MC_SQRT_K, MC_APEX_C = range(7)  # MC_APEX_C: the apex / cohesion
MC_RP = 7       # 3: the plane's return direction D b / (a . D b) (D's scale cancels: the loose softening keeps it)
MC_EDGE_C = 10  # 3: the compression edge's n / (n . l), n = rp1 x rp2 (t = n . (s - apex) / (n . l))
MC_EDGE_E = 13  # 3: the extension edge's
MC_PSI0 = 16    # 1 where psi = 0 (deviatoric flow: a trial at or beyond the apex's mean stress returns to the apex)
N_MC = 17


def material_constants(lam: float, G: float, sinphi: float, sinpsi: float) -> np.ndarray:
    """The constants vector (N_MC, float32) of the return maps for Lame's lambda, the shear modulus G, sin(phi) and
    sin(psi), computed in float64."""
    k = (1.0 + sinphi) / (1.0 - sinphi)
    mm = (1.0 + sinpsi) / (1.0 - sinpsi)
    l2g = lam + 2.0 * G
    D = np.array([[l2g, lam, lam], [lam, l2g, lam], [lam, lam, l2g]])

    def rp(a, b):
        return D @ b / (a @ D @ b)
    rp1 = rp(np.array([k, 0.0, -1.0]), np.array([mm, 0.0, -1.0]))
    rp2 = rp(np.array([0.0, k, -1.0]), np.array([0.0, mm, -1.0]))
    rp3 = rp(np.array([k, -1.0, 0.0]), np.array([mm, -1.0, 0.0]))
    nc, ne = np.cross(rp1, rp2), np.cross(rp1, rp3)
    nc /= nc @ np.array([1.0, 1.0, k])
    ne /= ne @ np.array([1.0, k, k])
    tanphi = sinphi / math.sqrt(1.0 - sinphi * sinphi)
    den = math.sqrt(9.0 + 12.0 * tanphi * tanphi)
    out = np.zeros(N_MC)
    out[:7] = sinphi, sinpsi, tanphi / den, 3.0 / den, k, math.sqrt(k), 2.0 * math.sqrt(k) / (k - 1.0)
    out[MC_RP:MC_RP + 3], out[MC_EDGE_C:MC_EDGE_C + 3], out[MC_EDGE_E:MC_EDGE_E + 3] = rp1, nc, ne
    out[MC_PSI0] = 1.0 if sinpsi == 0.0 else 0.0
    return out.astype(np.float32)


@ti.func
def _vec3(mc, i: ti.template()):
    return ti.Vector([mc[i], mc[i + 1], mc[i + 2]])


@ti.func
def mc_return(s, mc, coh):
    """Mohr–Coulomb return of sorted principal stresses s (s0 >= s1 >= s2, tension +),
    closed form after Clausen et al. (2006), non-associated (potential angle psi); mc: the material's
    `material_constants`."""
    k = mc[MC_K]
    sc = 2.0 * coh * mc[MC_SQRT_K]
    apex = coh * mc[MC_APEX_C]
    f = k * s[0] - s[2] - sc
    out = s
    if f > 0:
        sp = s - f * _vec3(mc, MC_RP)
        if sp[0] >= sp[1] and sp[1] >= sp[2]:
            out = sp
        else:
            sa = ti.Vector([apex, apex, apex])
            t = 0.0
            ldir = ti.Vector([1.0, 1.0, k])
            if sp[1] > sp[0]:
                # edge s0 = s1 (triaxial compression)
                t = _vec3(mc, MC_EDGE_C).dot(s - sa)
            else:
                # edge s1 = s2 (triaxial extension)
                ldir = ti.Vector([1.0, k, k])
                t = _vec3(mc, MC_EDGE_E).dot(s - sa)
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
def sym_square(S):
    """S @ S of a symmetric 3x3 matrix: its six distinct entries (from the upper triangle)."""
    a, b, c, d, e, f = S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]
    m01 = a * b + b * d + c * e
    m02 = a * c + b * e + c * f
    m12 = b * c + d * e + e * f
    return ti.Matrix([[a * a + b * b + c * c, m01, m02], [m01, b * b + d * d + e * e, m12],
                      [m02, m12, c * c + e * e + f * f]])


@ti.func
def diag3(w):
    return ti.Matrix([[w[0], 0.0, 0.0], [0.0, w[1], 0.0], [0.0, 0.0, w[2]]])


@ti.func
def update_stress(sg, nC, dt, lam, G, model, mc, coh, tc):
    """One substep of the stress of a particle with velocity gradient nC: elastic trial
    (Jaumann rate), then the return map of `model` (MODEL_MC / MODEL_DP) with the material's constants mc
    (`material_constants`: friction sin(phi), dilatancy sin(psi), ...), cohesion coh and tension cut-off tc
    (< 0: the MC apex)."""
    I3 = ti.Matrix.identity(ti.f32, 3)
    Dm = 0.5 * (nC + nC.transpose())
    Wm = 0.5 * (nC - nC.transpose())
    X = Wm @ sg  # the spin terms W s - s W = X + X^T for a symmetric s (W antisymmetric): one product, not two
    sg += dt * (lam * Dm.trace() * I3 + 2.0 * G * Dm + X + X.transpose())
    sg = 0.5 * (sg + sg.transpose())
    # cheap pre-test: inside the Drucker-Prager cone inscribed in Mohr-Coulomb (and below the
    # cut-off) means elastic; only the rest pays for eigenvalues
    I1 = sg.trace()
    dev = sg - I1 / 3.0 * I3
    sj = ti.sqrt(0.5 * (dev * dev).sum())
    surely_elastic = sj + mc[MC_DP_A] * I1 - mc[MC_DP_B] * coh < 0.0
    if tc >= 0 and I1 / 3.0 + 2.0 * sj / ti.sqrt(3.0) > tc:
        surely_elastic = False
    apex = coh * mc[MC_APEX_C]
    if surely_elastic:
        pass
    elif model == MODEL_MC and mc[MC_PSI0] > 0.0 and I1 >= 3.0 * apex:
        # with psi = 0 every return keeps the mean stress (the flow directions are deviatoric), and at or beyond
        # the apex's mean stress no point of the surface has it but the apex: the return is the apex, no
        # eigenvalues needed (a dilated particle's common case: a quarter of a dig's active particles)
        sg = ti.min(apex, tc if tc >= 0 else apex) * I3
    elif model == MODEL_MC:
        # exact yield test on closed-form principal stresses; only plastic particles pay for
        # the eigenvectors and the return
        ev = eigvals(sg)
        fy = mc[MC_K] * ev[0] - ev[2] - 2.0 * coh * mc[MC_SQRT_K]
        if fy > 1e-6 * (ti.abs(ev[0]) + ti.abs(ev[2]) + coh) or (tc >= 0 and ev[0] > tc):
            r0 = mc_return(ev, mc, coh)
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
                        wv = mc_return(wp, mc, coh)
                if tc >= 0:
                    wv = ti.min(wv, tc)
                if projectors:
                    # sigma = w1 I + (w0 - w1) P0 + (w2 - w1) P2, P0 = (s - e1)(s - e2) / ((e0 - e1)(e0 - e2)), P2
                    # likewise (their f32 error is of order eps (scale / gap)^2, below 3e-5 of the scale here)
                    # collected: sigma = (a + b) s^2 - (a (e1 + e2) + b (e0 + e1)) s + (w1 + a e1 e2 + b e0 e1) I,
                    # a = (w0 - w1) / ((e0 - e1)(e0 - e2)), b = (w2 - w1) / ((e0 - e2)(e1 - e2)); s^2 symmetric
                    g02 = ev[0] - ev[2]
                    a = (wv[0] - wv[1]) / (g01 * g02)
                    b = (wv[2] - wv[1]) / (g02 * g12)
                    sg = sym_square(sg) * (a + b) - (a * (ev[1] + ev[2]) + b * (ev[0] + ev[1])) * sg \
                        + (wv[1] + a * ev[1] * ev[2] + b * ev[0] * ev[1]) * I3
                else:
                    sg = Q @ diag3(wv) @ Q.transpose()
    else:
        sg = dp_return_tensor(sg, lam, G, mc[MC_SINPHI], mc[MC_SINPSI], coh)
        if tc >= 0:
            ev = eigvals(sg)
            if ev[0] > tc:
                wv, Q = sym_eig(sg)
                wv = ti.min(wv, tc)
                sg = Q @ diag3(wv) @ Q.transpose()
    return sg
