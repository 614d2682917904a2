"""Grid boundary conditions: the drift's walls (floor, side walls, face, roof arc) and the rigid
tool (oriented boxes moving kinematically). Taichi functions mixed into the solver; they read
its fields (tool parts, tool pose) and the drift constants it holds.

Both conditions are separating contact with Coulomb friction on grid velocities: only the
velocity into the surface is removed and the tangential velocity loses mu times it.
"""
import taichi as ti


@ti.func
def wall_bc(v, n, mu):
    """Velocity v at a surface with inward normal n: separating contact, Coulomb friction mu."""
    vn = v.dot(n)
    out = v
    if vn < 0:
        vt = v - vn * n
        vtn = vt.norm()
        scale = 0.0
        if vtn > 1e-12:
            scale = ti.max(0.0, 1.0 - mu * (-vn) / vtn)
        out = vt * scale
    return out


@ti.func
def in_box(xp, lo, hi):
    r = 0
    if xp[0] >= lo[0] and xp[1] >= lo[1] and xp[2] >= lo[2] and xp[0] <= hi[0] and xp[1] <= hi[1] and xp[2] <= hi[2]:
        r = 1
    return r


class BoundaryMixin:
    """The drift and tool conditions of MPMSolver (needs its fields; see solver.py)."""

    @ti.func
    def _drift_bc(self, v, xn):
        """Drift walls acting on a grid node at xn (on or outside a wall)."""
        if xn[2] <= 0.0:
            v = wall_bc(v, ti.Vector([0.0, 0.0, 1.0]), self.mu_floor)
        if xn[1] >= self.hw:
            v = wall_bc(v, ti.Vector([0.0, -1.0, 0.0]), self.mu_wall)
        if xn[1] <= -self.hw:
            v = wall_bc(v, ti.Vector([0.0, 1.0, 0.0]), self.mu_wall)
        if xn[0] >= self.L:
            v = wall_bc(v, ti.Vector([-1.0, 0.0, 0.0]), self.mu_wall)
        if xn[2] > self.wall_h:
            ry = xn[1]
            rz = xn[2] - self.roof_zc
            rr = ti.sqrt(ry * ry + rz * rz)
            if rr >= self.roof_R:
                v = wall_bc(v, -ti.Vector([0.0, ry, rz]) / rr, self.mu_wall)
        return v

    @ti.func
    def _outside(self, xp):
        """1 if a particle at xp has left the soil domain (beyond the escape tolerance)."""
        out = 0
        if xp[0] < self.x_min or xp[0] > self.L + self.tol or xp[2] < -self.tol or ti.abs(xp[1]) > self.hw + self.tol:
            out = 1
        elif xp[2] > self.wall_h:
            rz = xp[2] - self.roof_zc
            if ti.sqrt(xp[1] * xp[1] + rz * rz) > self.roof_R + self.tol:
                out = 1
        return out

    @ti.func
    def _tool_sd(self, e, xn, reach):
        """Signed distance of xn to env e's tool (min over parts) and the outward normal, where it is below
        `reach` (else a value above it: parts farther than reach are skipped)."""
        best = 1e9
        nrm = ti.Vector([0.0, 0.0, 1.0])
        for k in range(self.n_parts[None]):
            R = self.pw_R[e, k]
            q = R.transpose() @ (xn - self.pw_c[e, k])
            h = self.part_h[k]
            d = ti.abs(q) - h
            dmax = ti.max(d[0], ti.max(d[1], d[2]))
            if dmax > reach:
                # farther than `reach` along one of the box's axes, so farther from the box and from the bevelled
                # part inside it: it can be neither within reach nor the nearest part within reach (the caller
                # only uses a distance below it: the same result as the full test, without its root)
                continue
            dout = ti.max(d, 0.0)
            sd = dout.norm() + ti.min(dmax, 0.0)
            cp = self.part_clip[k]
            cn = ti.Vector([cp[0], cp[1], cp[2]])
            sc = cn.dot(q) - cp[3]  # the bevel's half-space: the part is the box cut by it
            if ti.max(sd, sc) < best:
                nl = cn
                if sc > sd:
                    best = sc
                else:
                    best = sd
                    nl = ti.Vector([0.0, 0.0, 0.0])
                    if dmax > 0:
                        for a in ti.static(range(3)):
                            nl[a] = dout[a] * (1.0 if q[a] >= 0 else -1.0)
                        nl = nl / ti.max(nl.norm(), 1e-12)
                    else:
                        ax = 0
                        if d[1] > d[ax]:
                            ax = 1
                        if d[2] > d[ax]:
                            ax = 2
                        nl[ax] = 1.0 if q[ax] >= 0 else -1.0
                nrm = R @ nl
        return best, nrm

    @ti.func
    def _tool_bc(self, e, v, m, xn, dt):
        """Tool condition at a node within the contact shell; returns (new v, reaction force on
        the tool, its moment about the tool frame origin)."""
        f = ti.Vector([0.0, 0.0, 0.0])
        tq = ti.Vector([0.0, 0.0, 0.0])
        sd, n = self._tool_sd(e, xn, self.tool_margin)
        if sd < self.tool_margin:
            r = xn - self.tpos[e]
            vt = self.tvel[e] + self.tomg[e].cross(r)
            vnew = vt + wall_bc(v - vt, n, self.tool_mu)
            f = -m * (vnew - v) / dt
            tq = r.cross(f)
            v = vnew
        return v, f, tq

    @ti.func
    def _edge_dist2(self, e, xp):
        """Squared distance of xp to env e's cutting edge (a segment): compared with a squared band, no root."""
        a = self.edge_w[e, 0]
        b = self.edge_w[e, 1]
        ab = b - a
        t = ti.min(1.0, ti.max(0.0, (xp - a).dot(ab) / ti.max(ab.dot(ab), 1e-12)))
        return (xp - (a + t * ab)).norm_sqr()

    @ti.func
    def _tool_prepare(self, e):
        """World transforms and bounding box of env e's tool parts at its current pose."""
        lo = ti.Vector([1e9, 1e9, 1e9])
        hi = ti.Vector([-1e9, -1e9, -1e9])
        llo = ti.Vector([1e9, 1e9, 1e9])
        lhi = ti.Vector([-1e9, -1e9, -1e9])
        for k in range(self.n_parts[None]):
            lext = ti.abs(self.part_R[k]) @ self.part_h[k]
            llo = ti.min(llo, self.part_c[k] - lext)
            lhi = ti.max(lhi, self.part_c[k] + lext)
            R = self.tR[e] @ self.part_R[k]
            c = self.tpos[e] + self.tR[e] @ self.part_c[k]
            self.pw_R[e, k] = R
            self.pw_c[e, k] = c
            ext = ti.abs(R) @ self.part_h[k]
            lo = ti.min(lo, c - ext)
            hi = ti.max(hi, c + ext)
        self.t_lo[e] = lo
        self.t_hi[e] = hi
        self.t_llo[e] = llo
        self.t_lhi[e] = lhi
        for s in ti.static(range(2)):
            self.edge_w[e, s] = self.tpos[e] + self.tR[e] @ self.edge_local[s]

    @ti.func
    def _tool_advance(self, e, dt):
        """Advance env e's tool kinematically by dt with its linear and angular velocity."""
        self.tpos[e] += self.tvel[e] * dt
        w = self.tomg[e]
        th = w.norm() * dt
        if th > 0:
            a = w / w.norm()
            K = ti.Matrix([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            Rot = ti.Matrix.identity(ti.f32, 3) + ti.sin(th) * K + (1.0 - ti.cos(th)) * (K @ K)
            R = Rot @ self.tR[e]
            # re-orthonormalise (Gram-Schmidt on columns)
            c0 = ti.Vector([R[0, 0], R[1, 0], R[2, 0]]).normalized()
            c1 = ti.Vector([R[0, 1], R[1, 1], R[2, 1]])
            c1 = (c1 - c0.dot(c1) * c0).normalized()
            c2 = c0.cross(c1)
            self.tR[e] = ti.Matrix.cols([c0, c1, c2])
        self._tool_prepare(e)
