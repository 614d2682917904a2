"""Symmetric 3x3 eigen-decompositions in f32 for the return maps (Taichi functions).

`eigvals` (trigonometric closed form) serves the yield test; `eigvecs` + one Jacobi sweep
(`sym_eig`) give the principal directions of the particles that yield. Taichi's analytic
`sym_eig` lost orthogonality in f32 for near-repeated eigenvalues and blew up the stress,
hence these.
"""
import taichi as ti


@ti.func
def sym_eig(A, sweeps: ti.template() = 8):
    """Eigen-decomposition of a symmetric 3x3 matrix by cyclic Jacobi rotations (robust for
    repeated eigenvalues, where taichi's analytic sym_eig loses orthogonality in f32).
    Returns (eigenvalues, eigenvectors as columns)."""
    V = ti.Matrix.identity(ti.f32, 3)
    for _sweep in range(sweeps):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        dia = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if off <= 1e-12 * dia + 1e-30:
            break
        for pqr in ti.static([(0, 1, 2), (0, 2, 1), (1, 2, 0)]):
            p, q, r = pqr
            apq = A[p, q]
            if ti.abs(apq) > 1e-30:
                th = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (ti.abs(th) + ti.sqrt(th * th + 1.0))
                if th < 0:
                    t = -t
                c = 1.0 / ti.sqrt(t * t + 1.0)
                sn = t * c
                arp = c * A[r, p] - sn * A[r, q]
                arq = sn * A[r, p] + c * A[r, q]
                A[p, p] = A[p, p] - t * apq
                A[q, q] = A[q, q] + t * apq
                A[p, q] = 0.0
                A[q, p] = 0.0
                A[r, p] = arp
                A[p, r] = arp
                A[r, q] = arq
                A[q, r] = arq
                for k in ti.static(range(3)):
                    vkp = V[k, p]
                    vkq = V[k, q]
                    V[k, p] = c * vkp - sn * vkq
                    V[k, q] = sn * vkp + c * vkq
    return ti.Vector([A[0, 0], A[1, 1], A[2, 2]]), V


@ti.func
def null_vec(M):
    """Unit vector spanning the null space of a rank-2 symmetric 3x3 matrix (the
    largest cross product of two of its rows)."""
    r0 = ti.Vector([M[0, 0], M[0, 1], M[0, 2]])
    r1 = ti.Vector([M[1, 0], M[1, 1], M[1, 2]])
    r2 = ti.Vector([M[2, 0], M[2, 1], M[2, 2]])
    c = r0.cross(r1)
    n = c.norm_sqr()
    c2 = r0.cross(r2)
    n2 = c2.norm_sqr()
    if n2 > n:
        c = c2
        n = n2
    c3 = r1.cross(r2)
    n3 = c3.norm_sqr()
    if n3 > n:
        c = c3
        n = n3
    return c / ti.sqrt(ti.max(n, 1e-37))


@ti.func
def eigvecs(A, ev):
    """Eigenvectors (columns, matching the descending eigenvalues ev) of a symmetric 3x3
    matrix in closed form: the most isolated eigenvalue's vector first (null space of
    A - ev I by cross products of rows), the second orthogonalised against it, the third
    their cross product. Where two eigenvalues nearly coincide, any orthonormal pair in
    their plane is an eigenbasis up to an error of the size of their gap, so the spectral
    reconstruction stays accurate to f32 round-off."""
    I3 = ti.Matrix.identity(ti.f32, 3)
    g01 = ev[0] - ev[1]
    g12 = ev[1] - ev[2]
    Q = I3
    if ti.max(g01, g12) > 1e-7 * (ti.abs(ev[0]) + ti.abs(ev[2])) + 1e-30:
        ia = 0
        ib = 2
        if g01 < g12:
            ia = 2
            ib = 0
        va = null_vec(A - ev[ia] * I3)
        vb = null_vec(A - ev[ib] * I3)
        vb = vb - vb.dot(va) * va
        nb = vb.norm()
        if nb < 1e-3:
            # degenerate pair: any unit vector orthogonal to va
            t = ti.Vector([1.0, 0.0, 0.0])
            if ti.abs(va[0]) > 0.6:
                t = ti.Vector([0.0, 1.0, 0.0])
            vb = t - t.dot(va) * va
            nb = vb.norm()
        vb = vb / nb
        v0 = va
        v2 = vb
        if ia == 2:
            v0 = vb
            v2 = va
        v1 = v2.cross(v0)
        Q = ti.Matrix.cols([v0, v1, v2])
    return Q


#: acos(x) = sqrt(1 - x) P(x) on [0, 1], P of degree 7 (Abramowitz & Stegun 4.4.46, |error| <= 2e-8)
_ACOS = (1.5707963050, -0.2145988016, 0.0889789874, -0.0501743046, 0.0308918810, -0.0170881256, 0.0066700901,
         -0.0012624911)


@ti.func
def acos_poly(x):
    """acos(x) for x in [-1, 1] to f32 round-off, inline (ti.acos on the CPU is a libm call)."""
    a = ti.abs(x)
    p = _ACOS[7]
    for i in ti.static(range(6, -1, -1)):
        p = p * a + _ACOS[i]
    r = ti.sqrt(1.0 - a) * p
    if x < 0:
        r = 3.1415926535897932 - r
    return r


@ti.func
def cos_sin_third(t):
    """cos and sin of t in [0, pi/3] by their Taylor polynomials to t^10 and t^11 (remainders below 4e-9)."""
    t2 = t * t
    c = 1.0 + t2 * (-1.0 / 2.0 + t2 * (1.0 / 24.0 + t2 * (-1.0 / 720.0 + t2 * (1.0 / 40320.0 + t2 * (-1.0 / 3628800.0)))))
    s = t * (1.0 + t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 + t2 * (-1.0 / 5040.0 + t2 * (1.0 / 362880.0
                                                                                     + t2 * (-1.0 / 39916800.0))))))
    return c, s


@ti.func
def eigvals(A):
    """Eigenvalues of a symmetric 3x3 matrix, descending (trigonometric closed form; accurate to f32 round-off of
    the stress). The trigonometry is inline polynomials: libm's acosf and cosf, called three times a plastic
    particle, took 8 % of a loading's worker time (perf, 24 Dec, ninth sitting); cos(phi + 2 pi / 3) = -cos(phi) / 2 -
    sin(phi) sqrt(3) / 2."""
    q = A.trace() / 3.0
    p1 = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
    p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * p1
    out = ti.Vector([q, q, q])
    if p2 > 1e-20 * (q * q) + 1e-30:
        pp = ti.sqrt(p2 / 6.0)
        B = (A - q * ti.Matrix.identity(ti.f32, 3)) / pp
        r = ti.min(1.0, ti.max(-1.0, 0.5 * B.determinant()))
        c, s = cos_sin_third(acos_poly(r) / 3.0)
        e1 = q + 2.0 * pp * c
        e3 = q - pp * (c + 1.7320508075688772 * s)
        out = ti.Vector([e1, 3.0 * q - e1 - e3, e3])
    return out


@ti.func
def sort3(w, Q):
    # sort eigenpairs descending (w[0] >= w[1] >= w[2])
    for _ in ti.static(range(2)):
        for a in ti.static(range(2)):
            if w[a] < w[a + 1]:
                t = w[a]
                w[a] = w[a + 1]
                w[a + 1] = t
                for r in ti.static(range(3)):
                    tq = Q[r, a]
                    Q[r, a] = Q[r, a + 1]
                    Q[r, a + 1] = tq
    return w, Q
