"""The substep's transfers (Taichi functions and kernels mixed into MPMSolver, soil_mpm/solver.py): P2G into the
partitions' private grid copies, the grid pass over the visited columns (the terrain's static mass and stress force,
gravity, the tool and drift conditions, the tool's reaction), and G2P (the stress update of soil_mpm/constitutive.py,
advection, the error and merge tests), fused with the next substep's P2G where the active set cannot change."""
import taichi as ti

from .boundary import in_box
from .constitutive import update_stress
from .zone import ACTIVE, FAILED, FORCE_SCALE, MASS_SCALE, WANT_SLEEP


class TransferMixin:
    """P2G, the grid pass and G2P of MPMSolver (its fields; see solver.py)."""

    @ti.func
    def _node_pos(self, I):
        return ti.Vector([self.ox, self.oy, self.oz]) + I.cast(ti.f32) * self.dx

    @ti.func
    def _weights(self, xp):
        Xp = (xp - ti.Vector([self.ox, self.oy, self.oz])) * self.inv_dx
        base = ti.cast(Xp - 0.5, ti.i32)
        fx = Xp - base.cast(ti.f32)
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        return base, fx, w

    @ti.func
    def _nonfinite3(self, v):
        # bit test of the exponent: robust under fast-math (a float compare may be folded)
        r = 0
        for a in ti.static(range(3)):
            if (ti.bit_cast(v[a], ti.i32) & 0x7F800000) == 0x7F800000:
                r = 1
        return r

    # Taichi's CPU backend pays about 0.1 ms to dispatch each parallel loop on the project's
    # machines (a trivial kernel launch costs 25 us): the substep has two parallel loops, the
    # grid pass and a fused G2P + P2G for the next substep; small loops are serialised.
    @ti.kernel
    def k_p2g(self, dt: ti.f32, stamp: ti.i32, serial: ti.template()):
        """P2G of every active particle (partition c of env e's list into grid copy c); `serial`: on the calling
        thread (the same partitions in the same order, so the same bits as on the pool)."""
        ti.loop_config(block_dim=1, block_dim_adaptive=False, serialize=serial)  # one task a partition
        for e, c in ti.ndrange(self.E, self.K):
            self._p2g_part(e, c, dt, stamp)

    @ti.func
    def _p2g_part(self, e, c, dt, stamp):
        """P2G of partition c of env e's active list into grid copy c, and the partition's stencil z range."""
        self._part_pass(e, c, dt, 0, stamp, False, True)

    @ti.func
    def _g2p_scatter_part(self, e, c, dt, zone_on, stamp):
        """G2P of partition c of env e, each particle followed by its P2G for the next substep (stamp)."""
        self._part_pass(e, c, dt, zone_on, stamp, True, True)

    @ti.func
    def _g2p_part(self, e, c, dt, zone_on):
        """G2P of partition c of env e (no scatter after it)."""
        self._part_pass(e, c, dt, zone_on, 0, True, False)

    @ti.func
    def _part_pass(self, e, c, dt, zone_on, stamp, gather: ti.template(), scatter: ti.template()):
        """Partition c of env e's active list, particle by particle: its G2P (gather), then its P2G into grid copy
        c (scatter, columns stamped 2*stamp), skipping failed particles; with scatter, the stencils' z range."""
        lo, hi, pm = self._partition(e, c)
        zlo = self.NZ
        zhi = -1
        for k in range(lo, hi):
            p = self.alist[e, k]
            if self.state[e, p] != FAILED:  # frozen until the list is compacted
                if ti.static(gather):
                    self._g2p(e, p, dt, zone_on)
                if ti.static(scatter):
                    if self.state[e, p] != FAILED:
                        bz = self._scatter(c, e, p, dt, pm, stamp)
                        zlo = ti.min(zlo, bz)
                        zhi = ti.max(zhi, bz)
        if ti.static(scatter):
            self.zr[c, e, 0] = zlo
            self.zr[c, e, 1] = zhi

    @ti.func
    def _tool_reaction(self, e, dt, check, stamp):
        """Env e's tool reaction and fastest node summed over the visited columns (in column order), the check
        substep's column box, and the tool advanced by dt."""
        fs = ti.Vector([0.0, 0.0, 0.0], ti.f64)
        ts = ti.Vector([0.0, 0.0, 0.0], ti.f64)
        vm = self.vmax_step[e]
        i0, i1, j0, j1 = self.NX, -1, self.NY, -1  # the columns' bounding box (check substeps: zone.py's activation)
        for i, j in ti.ndrange(self.NX, self.NY):
            if self.chit[e, i, j] >= 2 * stamp:
                fs += self.col_f[e, i, j].cast(ti.f64)
                ts += self.col_t[e, i, j].cast(ti.f64)
                vm = ti.max(vm, self.col_v[e, i, j])
                i0 = ti.min(i0, i)
                i1 = ti.max(i1, i)
                j0 = ti.min(j0, j)
                j1 = ti.max(j1, j)
        self.vmax_step[e] = vm
        if check:
            self.cbox[e, 0] = i0
            self.cbox[e, 1] = i1
            self.cbox[e, 2] = j0
            self.cbox[e, 3] = j1
        if self.tool_on[e]:
            self.imp_f[e] += fs * dt
            self.imp_t[e] += ts * dt
            self._tool_advance(e, dt)

    @ti.func
    def _partition(self, e, c):
        """Partition c of env e's active list: [lo, hi) and the particle mass."""
        n = self.n_act[e]
        return c * n // self.K, (c + 1) * n // self.K, self.rho[e] * self.p_vol

    @ti.kernel
    def k_substep(self, dt: ti.f32, damping: ti.f32, check: ti.i32, zone_on: ti.i32, stamp: ti.i32,
                  scatter_next: ti.template()):
        """One substep (the grid holds this substep's P2G, columns stamped 2*stamp): grid update,
        tool reaction, G2P; with scatter_next the P2G of the next substep (same dt) follows each
        particle's G2P in the same loop."""
        # 1. grid update of the visited columns; on check substeps also of a one-column ring
        #    around them (its static-only nodes are tested for balance: terrain next to the
        #    zone that lost support), or of every column after a terrain edit (full_check)
        if ti.static(self.serial):  # a struct-for cannot be serialised: the same columns in a range-for
            ti.loop_config(serialize=True)
            for e, i, j in ti.ndrange(self.E, self.NX, self.NY):
                self._visit_column(e, i, j, dt, damping, check, stamp)
        else:
            for e, i, j in self.chit:
                self._visit_column(e, i, j, dt, damping, check, stamp)
        # 2. the tool's reaction and the grid speed; advance the tool (serial: small)
        ti.loop_config(serialize=True)
        for e in range(self.E):
            self._tool_reaction(e, dt, check, stamp)
        # 3. G2P (stress update, advection, errors, the merge test) [+ P2G of the next substep]
        if ti.static(scatter_next):
            ti.loop_config(block_dim=1, block_dim_adaptive=False, serialize=self.serial)  # one task a partition
            for e, c in ti.ndrange(self.E, self.K):
                self._g2p_scatter_part(e, c, dt, zone_on, stamp + 1)
        else:
            ti.loop_config(serialize=self.serial)
            for e, k in ti.ndrange(self.E, self.nmax_act[None]):
                if k < self.n_act[e]:
                    p = self.alist[e, k]
                    if self.state[e, p] != FAILED:
                        self._g2p(e, p, dt, zone_on)

    @ti.func
    def _visit_column(self, e, i, j, dt, damping, check, stamp):
        """The grid pass on column (i, j) of env e if the scatter visited it this substep, or (check
        substeps) if it lies in the one-column ring around the visited ones (then stamped 2*stamp + 1)."""
        visit = self.chit[e, i, j] == 2 * stamp
        if check and not visit:
            ring = self.full_check[e]
            for a, b in ti.static(ti.ndrange((-1, 2), (-1, 2))):
                ia = ti.min(ti.max(i + a, 0), self.NX - 1)
                jb = ti.min(ti.max(j + b, 0), self.NY - 1)
                if self.chit[e, ia, jb] == 2 * stamp:
                    ring = 1
            if ring:
                visit = True
                self.chit[e, i, j] = 2 * stamp + 1
        if visit:
            # the nodes the scatter can have written: the stencil bases' z range of every partition
            # (nodes above and below hold no mass, and G2P reads only nodes its particle wrote); on
            # check substeps the whole column (static-only nodes are tested for balance)
            k0 = 0
            k1 = self.NZ
            if not check:
                k0 = self.NZ
                k1 = 0
                for c in ti.static(range(self.K)):
                    k0 = ti.min(k0, self.zr[c, e, 0])
                    k1 = ti.max(k1, self.zr[c, e, 1] + 3)
            self._grid_column(e, i, j, dt, damping, check, k0, k1)

    @ti.func
    def _scatter(self, c, e, p, dt, pm, stamp):
        """P2G of particle p into grid copy c; returns its stencil base's z index.

        A node's momentum w (m v + A (x_i - x_p)), A the affine matrix, is w (m0 + i a_0 + j a_1 + k a_2) with
        m0 = m v - A fx dx and a_c = dx A[:, c] (x_i - x_p = ((i, j, k) - fx) dx): the sums are built along the
        stencil's axes, three additions a node instead of a matrix-vector product (the same sum, rounded
        differently)."""
        xp = self.x[e, p]
        base, fx, w = self._weights(xp)
        stress = (-dt * self.p_vol * self.J[e, p] * 4.0 * self.inv_dx * self.inv_dx) * self.sig[e, p]
        affine = stress + pm * self.C[e, p]
        m0 = pm * self.v[e, p] - affine @ (fx * self.dx)
        a0 = self.dx * ti.Vector([affine[0, 0], affine[1, 0], affine[2, 0]])
        a1 = self.dx * ti.Vector([affine[0, 1], affine[1, 1], affine[2, 1]])
        a2 = self.dx * ti.Vector([affine[0, 2], affine[1, 2], affine[2, 2]])
        for a, b in ti.static(ti.ndrange(3, 3)):
            self.chit[e, base[0] + a, base[1] + b] = 2 * stamp
        mi = [m0, m0 + a0, m0 + 2.0 * a0]
        for i in ti.static(range(3)):
            mij = [mi[i], mi[i] + a1, mi[i] + 2.0 * a1]
            for j in ti.static(range(3)):
                wij = w[i][0] * w[j][1]
                mijk = [mij[j], mij[j] + a2, mij[j] + 2.0 * a2]
                for k in ti.static(range(3)):
                    wt = wij * w[k][2]
                    mom = wt * mijk[k]
                    I = base + ti.Vector([i, j, k])
                    # plain load/add/store: only this partition's thread writes grid copy c
                    self.g4[c, e, I] = self.g4[c, e, I] + ti.Vector([mom[0], mom[1], mom[2], wt * pm])
        return base[2]

    @ti.func
    def _grid_column(self, e, i, j, dt, damping, check, k0, k1):
        """Grid update of column (i, j) of env e: momentum to velocity with the terrain's
        static mass and stress force, gravity, tool and drift conditions; the column's tool
        reaction and fastest node; the terrain-balance flags."""
        fsum = ti.Vector([0.0, 0.0, 0.0])
        tsum = ti.Vector([0.0, 0.0, 0.0])
        vmax = 0.0
        pm = self.rho[e] * self.p_vol
        meps = 1e-4 * pm
        tool = self.tool_on[e]
        lo = self.t_lo[e] - self.tool_margin
        hi = self.t_hi[e] + self.tool_margin
        for k in range(k0, k1):
            g4 = ti.Vector([0.0, 0.0, 0.0, 0.0])
            for c in ti.static(range(self.K)):
                g4 += self.g4[c, e, i, j, k]
                self.g4[c, e, i, j, k] = ti.Vector([0.0, 0.0, 0.0, 0.0])
            ma = g4[3]
            v = ti.Vector([0.0, 0.0, 0.0])
            wake = 0
            if ma > 0.0 or check:
                ms = ti.cast(self.sm[e, i, j, k], ti.f32) * (1.0 / MASS_SCALE)
                m = ma + ms
                if m > meps:
                    sf = ti.cast(self.sf[e, i, j, k], ti.f32) * (1.0 / FORCE_SCALE)
                    v = (ti.Vector([g4[0], g4[1], g4[2]]) + dt * sf) / m
                    v[2] -= dt * self.gravity
                    if damping > 0:
                        v *= ti.max(0.0, 1.0 - damping * dt)
                    xn = self._node_pos(ti.Vector([i, j, k]))
                    # Nodes on or below the drift floor obey the floor alone: the tool does not
                    # drive them (soil trapped between the bucket's floor plate and the drift
                    # floor was squeezed and thrown out when the bucket lifted: docs, blow-ups).
                    if tool and ma > 0.0 and xn[2] > 0.0 and in_box(xn, lo, hi):
                        v, f, tq = self._tool_bc(e, v, m, xn, dt)
                        fsum += f
                        tsum += tq
                    v = self._drift_bc(v, xn)
                    vn = v.norm()
                    if ma == 0.0:
                        # static-only node (check substeps): its terrain wakes if it is out of
                        # balance; it does not move itself
                        if vn > self.a_wake * dt:
                            wake = 1
                        v = ti.Vector([0.0, 0.0, 0.0])
                    else:
                        vmax = ti.max(vmax, vn)
                        if vn > self.v_wake:
                            wake = 1
            self.gv[e, i, j, k] = v
            self.gwake[e, i, j, k] = ti.cast(wake, ti.i8)
        self.col_f[e, i, j] = fsum
        self.col_t[e, i, j] = tsum
        self.col_v[e, i, j] = vmax

    @ti.func
    def _g2p(self, e, p, dt, zone_on):
        xp = self.x[e, p]
        base, fx, w = self._weights(xp)
        # v = sum w v_i; C = 4/dx sum w v_i ((i, j, k) - fx)^T = 4/dx (sum w v_i (i, j, k)^T - v fx^T), the first
        # sum built along the stencil's axes (s_c: the weighted velocities times the node's index along axis c)
        nv = ti.Vector([0.0, 0.0, 0.0])
        s0 = ti.Vector([0.0, 0.0, 0.0])
        s1 = ti.Vector([0.0, 0.0, 0.0])
        s2 = ti.Vector([0.0, 0.0, 0.0])
        for i in ti.static(range(3)):
            vi = ti.Vector([0.0, 0.0, 0.0])
            for j in ti.static(range(3)):
                wij = w[i][0] * w[j][1]
                wv0 = wij * w[0][2] * self.gv[e, base + ti.Vector([i, j, 0])]
                wv1 = wij * w[1][2] * self.gv[e, base + ti.Vector([i, j, 1])]
                wv2 = wij * w[2][2] * self.gv[e, base + ti.Vector([i, j, 2])]
                vij = wv0 + wv1 + wv2
                s2 += wv1 + 2.0 * wv2
                if ti.static(j == 1):
                    s1 += vij
                if ti.static(j == 2):
                    s1 += 2.0 * vij
                vi += vij
            if ti.static(i == 1):
                s0 += vi
            if ti.static(i == 2):
                s0 += 2.0 * vi
            nv += vi
        nC = (4.0 * self.inv_dx) * (ti.Matrix.cols([s0, s1, s2]) - nv.outer_product(fx))
        coh = self.coh[e]
        tool = self.tool_on[e]
        if tool and self.has_edge[None]:
            if self._edge_dist2(e, xp) < self.edge_band * self.edge_band:
                coh *= self.pen_scale[e]
        Jp = self.J[e, p]
        soft = 1.0
        if ti.static(self.loose_soft):
            # a dilated particle's moduli / J: its wave speed stays the settled pile's (config: loose_softening)
            soft = 1.0 / ti.max(Jp, 1.0)
        sg = update_stress(self.sig[e, p], nC, dt, soft * self.lam[e], soft * self.mu[e], self.model[e],
                           self.mcc[e], coh, self.tcut[e])
        Jn = Jp * (ti.Matrix.identity(ti.f32, 3) + dt * nC).determinant()
        if Jn > self.j_loose:
            # loose: dilated past material.loose_volume_ratio the rock has no contact network
            # and carries no stress; J held (else J sigma grows without bound on separating
            # grains and throws the nodes they touch: the start-of-loading blow-ups)
            Jn = self.j_loose
            sg = ti.Matrix.zero(ti.f32, 3, 3)
        self.sig[e, p] = sg
        self.J[e, p] = Jn
        xn = xp + dt * nv
        self.v[e, p] = nv
        self.C[e, p] = nC
        self.x[e, p] = xn
        bad_nan = self._nonfinite3(xn) + self._nonfinite3(nv) + self._nonfinite3(sg @ ti.Vector([1.0, 1.0, 1.0]))
        if bad_nan > 0:
            self.state[e, p] = FAILED
            self.changed[e] = 1
            ti.atomic_add(self.err_nan[e], 1)
            ti.atomic_min(self.err_first[e], p)
        elif self._outside(xn):
            self.state[e, p] = FAILED
            self.changed[e] = 1
            ti.atomic_add(self.err_esc[e], 1)
            ti.atomic_min(self.err_first[e], p)
        elif zone_on:
            # merge test: at rest outside the zone for t_sleep
            near = 0
            if tool:
                near = self._in_zone(e, xn)
            # squared: no roots (|v| < v_sleep and |C| dx < v_sleep)
            vs2 = self.v_sleep * self.v_sleep
            if (not near) and nv.norm_sqr() < vs2 and nC.norm_sqr() * (self.dx * self.dx) < vs2:
                self.calm[e, p] += dt
                if self.calm[e, p] >= self.t_sleep:
                    self.state[e, p] = WANT_SLEEP
            else:
                self.calm[e, p] = 0.0
                self.state[e, p] = ACTIVE
