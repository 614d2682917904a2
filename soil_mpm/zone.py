"""The active zone and the static terrain (Taichi functions and kernels mixed into the solver).

The pile is split into two kinds of particles:

* **active** particles are simulated: they are listed in a compact list ``alist`` (in particle
  order, so every pass over them is deterministic) and every per-substep loop (P2G, grid,
  G2P, the merge test) runs over that list only;
* **terrain** particles (state ASLEEP) are the soil at rest: frozen position and stress, no
  per-substep cost. Their mass and stress divergence live on a static grid (``sm``, ``sf``)
  that the grid update adds to the active particles' grid, so the zone rests on and is
  confined by the terrain (geostatic support).

The **zone** is the tool's bounding box grown by ``zone.margin`` on every side (the bucket,
its contents and the passive wedge ahead of the cutting edge). Terrain inside it is activated;
active particles outside it merge back into the terrain once they have been at rest for
``zone.t_rest``. Terrain outside the zone also wakes where the grid says it lost its balance:
a static-only node next to the active soil whose unbalanced acceleration exceeds
``zone.a_wake``, or a node moving faster than ``zone.v_wake`` (support removed, an avalanche).

The static grid is accumulated in 64-bit fixed point: a particle's contribution is the same
integer when it merges and when it wakes, so the terrain's grid is exact at all times (mass is
conserved to the bit, no periodic rebuild) and its sums do not depend on the order of the
atomic adds (runs stay bit-for-bit deterministic with parallel merging and waking).
"""
import taichi as ti

from .boundary import in_box

ACTIVE, WANT_SLEEP, ASLEEP, FAILED = 0, 1, 2, 3
MASS_SCALE = float(2 ** 24)   # fixed-point units per kg on the static grid
BLOCK = 64                    # particles (in particle order) per bounding box of the activation scan
EMPTY = 1e30                  # an empty block's box: lo = EMPTY, hi = -EMPTY (meets nothing)
FORCE_SCALE = float(2 ** 16)  # fixed-point units per N


@ti.func
def to_fixed(v, scale):
    return ti.cast(ti.floor(ti.cast(v, ti.f64) * scale + 0.5), ti.i64)


class ZoneMixin:
    """Active list, terrain grid, merging and activation of MPMSolver (see solver.py)."""

    @ti.func
    def _static_add(self, e, p, sign):
        """Add (sign = 1) or remove (sign = -1) terrain particle p's constant grid contribution:
        its mass and its stress divergence (the P2G stress term without dt)."""
        pm = self.rho[e] * self.p_vol
        base, fx, w = self._weights(self.x[e, p])
        stress = (-self.p_vol * self.J[e, p] * 4.0 * self.inv_dx * self.inv_dx) * self.sig[e, p]
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            offs = ti.Vector([i, j, k])
            dpos = (offs.cast(ti.f32) - fx) * self.dx
            wt = w[i][0] * w[j][1] * w[k][2]
            I = base + offs
            fm = to_fixed(wt * pm, MASS_SCALE)
            ff = stress @ dpos * wt
            ti.atomic_add(self.sm[e, I], sign * fm)
            for a in ti.static(range(3)):
                ti.atomic_add(self.sf[e, I][a], sign * to_fixed(ff[a], FORCE_SCALE))

    @ti.func
    def _block_grow(self, e, p):
        """Grow particle p's block box to hold it (the box of the block's terrain; it only grows between
        terrain rebuilds, so it may also hold particles that woke since: a superset, which is all the scan needs)."""
        b = p // BLOCK
        for a in ti.static(range(3)):
            ti.atomic_min(self.blo[e, b][a], self.x[e, p][a])
            ti.atomic_max(self.bhi[e, b][a], self.x[e, p][a])

    @ti.func
    def _block_boxes(self, e):
        """Env e's block boxes from scratch: each block's terrain particles' bounding box (empty without terrain)."""
        for b in range(self.blo.shape[1]):
            self.blo[e, b] = ti.Vector([EMPTY, EMPTY, EMPTY])
            self.bhi[e, b] = ti.Vector([-EMPTY, -EMPTY, -EMPTY])
        for p in range(self.n_part[e]):
            if self.state[e, p] == ASLEEP:
                self._block_grow(e, p)

    @ti.func
    def _near_cbox(self, e, il, ih):
        """1 if the cells il..ih (x, y) meet the columns next to the check substep's visited ones (cbox)."""
        r = 0
        if (ih[0] + 1 >= self.cbox[e, 0] and il[0] <= self.cbox[e, 1] and ih[1] + 1 >= self.cbox[e, 2]
                and il[1] <= self.cbox[e, 3]):
            r = 1
        return r

    @ti.func
    def _block_may_wake(self, e, b):
        """1 unless no terrain particle of block b can pass the activation test: its box misses both the
        zone's world box (zlo, zhi) and the columns next to the check substep's visited ones (cbox)."""
        lo, hi = self.blo[e, b], self.bhi[e, b]
        r = 0
        if lo[0] <= hi[0]:
            if self.tool_on[e] and in_box(lo, ti.Vector([-EMPTY, -EMPTY, -EMPTY]), self.zhi[e]) \
                    and in_box(hi, self.zlo[e], ti.Vector([EMPTY, EMPTY, EMPTY])):
                r = 1
            if r == 0:  # the particle test's column index, at the box's corners (a monotone map)
                o = ti.Vector([self.ox, self.oy, self.oz])
                il = ti.cast((lo - o) * self.inv_dx, ti.i32)
                ih = ti.cast((hi - o) * self.inv_dx, ti.i32)
                r = self._near_cbox(e, il, ih)
        return r

    @ti.func
    def _zone_world_box(self, e):
        """The zone's (tool-frame box grown by the margin) bounding box in the world frame, padded by 1 mm
        for the f32 rounding of the particle test."""
        c = 0.5 * (self.t_llo[e] + self.t_lhi[e])
        h = 0.5 * (self.t_lhi[e] - self.t_llo[e]) + self.zone_margin
        R = self.tR[e]
        wc = self.tpos[e] + R @ c
        wh = ti.abs(R) @ h + 1e-3
        self.zlo[e] = wc - wh
        self.zhi[e] = wc + wh

    @ti.func
    def _zone_box(self, e):
        return self.t_lo[e] - self.zone_margin, self.t_hi[e] + self.zone_margin

    @ti.func
    def _in_zone(self, e, xp):
        """1 if xp lies in env e's zone: the tool's own (tool-frame) bounding box grown by the margin."""
        q = self.tR[e].transpose() @ (xp - self.tpos[e])
        return in_box(q, self.t_llo[e] - self.zone_margin, self.t_lhi[e] + self.zone_margin)

    @ti.func
    def _try_wake(self, e, p, zone_on, stamp):
        """Activate terrain particle p if it lies in the zone (or the zone is off) or next to an unbalanced node."""
        xp = self.x[e, p]
        wake = 0
        if zone_on == 0:
            wake = 1
        elif self.tool_on[e]:
            wake = self._in_zone(e, xp)
        if wake == 0:
            Ib = ti.cast((xp - ti.Vector([self.ox, self.oy, self.oz])) * self.inv_dx, ti.i32)
            near = self._near_cbox(e, Ib, Ib)
            for a, b in ti.static(ti.ndrange(2, 2)):
                if near and self.chit[e, Ib[0] + a, Ib[1] + b] >= 2 * stamp:
                    for c in ti.static(range(2)):
                        if self.gwake[e, Ib + ti.Vector([a, b, c])]:
                            wake = 1
        if wake:
            self._static_add(e, p, -1)
            self.state[e, p] = ACTIVE
            self.calm[e, p] = 0.0
            self.changed[e] = 1

    @ti.kernel
    def k_zone_update(self, zone_on: ti.i32, stamp: ti.i32):
        """After a check substep: merge calm particles into the terrain, activate terrain in the
        zone or next to unbalanced nodes, and rebuild the active list where it changed."""
        # merge (active list only; serial: a state test per particle, a few merges)
        ti.loop_config(serialize=True)
        for e, k in ti.ndrange(self.E, self.nmax_act[None]):
            if k < self.n_act[e]:
                self._merge(e, self.alist[e, k])
        # activation (terrain): a cheap test per terrain particle of each block whose box may meet the zone or
        # the unbalanced columns; O(pile / BLOCK) + O(blocks near the tool) every check_every substeps. The
        # per-substep loops never visit the terrain.
        ti.loop_config(serialize=True)
        for e in range(self.E):
            self._zone_world_box(e)
        ti.loop_config(serialize=self.serial)
        for e, b in ti.ndrange(self.E, (self.nmax_part[None] + BLOCK - 1) // BLOCK):
            self._scan_block(e, b, zone_on, stamp)
        ti.loop_config(serialize=True)
        for e in range(self.E):
            self.full_check[e] = 0
        self._f_compact()

    @ti.func
    def _merge(self, e, p):
        """Active particle p of env e joins the terrain if its merge test asked to (WANT_SLEEP)."""
        if self.state[e, p] == WANT_SLEEP:
            self.v[e, p] = ti.Vector([0.0, 0.0, 0.0])
            self.C[e, p] = ti.Matrix.zero(ti.f32, 3, 3)
            self.state[e, p] = ASLEEP
            self._static_add(e, p, 1)
            self._block_grow(e, p)
            self.changed[e] = 1

    @ti.func
    def _scan_block(self, e, b, zone_on, stamp):
        """The activation test of block b's terrain particles, if the block's box may meet the zone or the
        unbalanced columns."""
        p0 = b * BLOCK
        scan = 0
        if p0 < self.n_part[e]:
            if zone_on == 0:
                scan = 1
            else:
                scan = self._block_may_wake(e, b)
        if scan:
            for p in range(p0, ti.min(p0 + BLOCK, self.n_part[e])):
                if self.state[e, p] == ASLEEP:
                    self._try_wake(e, p, zone_on, stamp)

    @ti.func
    def _f_compact(self):
        """Rebuild the active list of every env flagged in ``changed`` (particle order)."""
        ti.loop_config(serialize=True)
        for _ in range(1):
            self._compact_all()

    @ti.func
    def _compact_all(self):
        """The body of _f_compact, for a caller already inside a loop (soil_mpm/step.py)."""
        m = 0
        for e in range(self.E):
            if self.changed[e]:
                cnt = 0
                for p in range(self.n_part[e]):
                    if self.state[e, p] <= WANT_SLEEP:
                        self.alist[e, cnt] = p
                        cnt += 1
                self.n_act[e] = cnt
                self.changed[e] = 0
            m = ti.max(m, self.n_act[e])
        self.nmax_act[None] = m

    @ti.kernel
    def k_terrain_rebuild(self, e: ti.i32):
        """Env e's static grid from scratch (after its particles or stresses were replaced)."""
        for i, j, k in ti.ndrange(self.NX, self.NY, self.NZ):
            self.sm[e, i, j, k] = 0
            self.sf[e, i, j, k] = ti.Vector([0, 0, 0], ti.i64)
        for p in range(self.n_part[e]):
            if self.state[e, p] == ASLEEP:
                self._static_add(e, p, 1)
        self._block_boxes(e)
        self.changed[e] = 1
        self.full_check[e] = 1
        self._f_compact()

    @ti.kernel
    def k_remove_rows(self, e: ti.i32, n: ti.i32, keep: ti.types.ndarray(), x: ti.types.ndarray()):
        """Env e's particles with keep[p] == 0 removed in place (MPMSolver.remove_particles): a removed terrain
        particle takes its integers back from the static grid, the kept ones move down their rows (in order: a row is
        written only after its own particle was read) with positions x (a terrain particle's unchanged) and the row
        fields of a `set_particles` (merge timer 0, an about-to-merge or failed particle active); then the block boxes
        from the terrain and the active list, and every column checked once, as after `k_terrain_rebuild`. n < 0:
        nothing (`MPMSolver.compile_removal`)."""
        ti.loop_config(serialize=True)
        for _ in range(ti.max(0, ti.min(n + 1, 1))):
            m = 0
            for p in range(n):
                if keep[p] == 0:
                    if self.state[e, p] == ASLEEP:
                        self._static_add(e, p, -1)
                else:
                    st = self.state[e, p]
                    if st == WANT_SLEEP or st == FAILED:
                        st = ACTIVE
                    self.x[e, m] = ti.Vector([x[p, 0], x[p, 1], x[p, 2]])
                    self.v[e, m] = self.v[e, p]
                    self.C[e, m] = self.C[e, p]
                    self.sig[e, m] = self.sig[e, p]
                    self.J[e, m] = self.J[e, p]
                    self.state[e, m] = st
                    self.calm[e, m] = 0.0
                    m += 1
            self.n_part[e] = m
            self._block_boxes(e)
            self.changed[e] = 1
            self.full_check[e] = 1
            self._compact_all()

    @ti.kernel
    def k_set_state(self, e: ti.i32, frm: ti.i32, to: ti.i32):
        """Every particle of env e in state `frm` (ACTIVE also takes WANT_SLEEP) goes to `to`;
        the caller rebuilds the terrain grid."""
        for p in range(self.n_part[e]):
            st = self.state[e, p]
            if st == frm or (frm == ACTIVE and st == WANT_SLEEP):
                self.state[e, p] = to
                self.calm[e, p] = 0.0
                if to == ASLEEP:
                    self.v[e, p] = ti.Vector([0.0, 0.0, 0.0])
                    self.C[e, p] = ti.Matrix.zero(ti.f32, 3, 3)
