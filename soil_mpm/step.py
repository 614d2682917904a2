"""A whole soil step (all of its substeps) in one kernel launch (a Taichi kernel mixed into MPMSolver, solver.py).

Why: Taichi's CPU launcher hands every parallel loop to its thread pool and sleeps until the pool is done, and the
pool's workers sleep on a condition variable between loops. On this project's 2-core VMs each parallel loop so costs
30-55 us of hand-offs (`docs/data/eighth/dispatch.py`: a loop of two trivial tasks 41-65 us against 10 us serialised),
and a substep needed two or three of them, with the active zone's work for both threads only 0.2-0.4 ms a substep.

How: one parallel loop of T tasks (T = the pool's threads, at most the P2G partitions K), each a persistent worker
that runs every substep of the step: task t owns the partitions c = t, t + T, ... of every env's active list (its
P2G, G2P and private grid copy, as before) and every T-th grid column and terrain block. Between the phases the
tasks meet at a spin barrier (`_barrier`); the small serial parts (the tool's reaction and kinematics, the merge
and the list compaction) run on task 0 between two barriers. Each phase's work is the same functions in the same
order whatever T is, so the bits do not depend on the thread count (tests/soil/test_threads.py).

*Requirements, named:* the T tasks must run at the same time, which holds when T <= the pool's threads (a task that
finds its partner not started spins until the pool wakes it; pinned workers, soil_mpm/affinity.py, make that
prompt). A spin barrier wastes its core while it waits, so on cores that other processes keep busy two tasks run
slower than one (measured: 2.6-3.1x against 8.8-9.5x beside two busy loops, docs/soil_mpm.md): there set
LHD_SOIL_STEP_TASKS=1 (the same bits). The one-thread processes (training workers, the process vector env, the test
suite) serialise the loop (T = 1, no waiting). Taichi's atomics are sequentially consistent read-modify-writes, which order every other memory access of
the task around them (no load is cached across a barrier).
"""
import taichi as ti

from .zone import BLOCK


class StepMixin:
    """MPMSolver.k_step: the soil step's substeps in one launch."""

    @ti.func
    def _barrier(self, sense, T):
        """Every one of the T tasks arrives before any leaves (sense-reversing: bar[0] counts arrivals, the last one
        resets it and flips bar[1]; the others spin until it flips). Returns the task's new sense."""
        s = 1 - sense
        if ti.atomic_add(self.bar[0], 1) == T - 1:
            ti.atomic_sub(self.bar[0], T)
            ti.atomic_xor(self.bar[1], 1)
        else:
            while ti.atomic_max(self.bar[1], -1) != s:  # an atomic read: never hoisted out of the loop
                pass
        return s

    @ti.func
    def _p2g_task(self, t, T, dt, stamp):
        for e in range(self.E):
            for q in range((self.K - t + T - 1) // T):
                self._p2g_part(e, t + q * T, dt, stamp)

    @ti.kernel
    def k_step(self, n: ti.i32, dt: ti.f32, damping: ti.f32, count0: ti.i32, stamp0: ti.i32, every: ti.i32,
               zone_on: ti.i32, T: ti.i32):
        """n substeps of dt; the substep counter and the column stamp were count0 and stamp0 before them."""
        ti.loop_config(block_dim=1, block_dim_adaptive=False, serialize=self.serial)  # one task a worker
        for t in range(T):
            sense = ti.atomic_max(self.bar[1], -1)
            ncol = self.NX * self.NY
            nblk = (self.nmax_part[None] + BLOCK - 1) // BLOCK
            for k in range(n):
                stamp = stamp0 + k + 1
                check = 0
                if (count0 + k + 1) % every == 0:
                    check = 1
                if k == 0:  # this substep's P2G (later ones come fused with the G2P before them)
                    self._p2g_task(t, T, dt, stamp)
                    sense = self._barrier(sense, T)
                # 1. grid update of the visited columns (on check substeps also of the ring around them)
                for e in range(self.E):
                    for q in range((ncol - t + T - 1) // T):
                        col = t + q * T
                        self._visit_column(e, col // self.NY, col % self.NY, dt, damping, check, stamp)
                sense = self._barrier(sense, T)
                # 2. the tool's reaction and the grid speed; the tool advanced (task 0: small)
                if t == 0:
                    for e in range(self.E):
                        self._tool_reaction(e, dt, check, stamp)
                sense = self._barrier(sense, T)
                # 3. G2P, fused with the next substep's P2G unless the active set may change (check substeps)
                #    or the step ends (the next dt is not known yet)
                for e in range(self.E):
                    for q in range((self.K - t + T - 1) // T):
                        c = t + q * T
                        if check == 0 and k < n - 1:
                            self._g2p_scatter_part(e, c, dt, zone_on, stamp + 1)
                        else:
                            self._g2p_part(e, c, dt, zone_on)
                sense = self._barrier(sense, T)
                if check:
                    # 4. merge calm particles (task 0), activate terrain (blocks shared), rebuild the lists (task 0)
                    if t == 0:
                        for e in range(self.E):
                            for kk in range(self.n_act[e]):
                                self._merge(e, self.alist[e, kk])
                            self._zone_world_box(e)
                    sense = self._barrier(sense, T)
                    for e in range(self.E):
                        for q in range((nblk - t + T - 1) // T):
                            self._scan_block(e, t + q * T, zone_on, stamp)
                    sense = self._barrier(sense, T)
                    if t == 0:
                        for e in range(self.E):
                            self.full_check[e] = 0
                        self._compact_all()
                    sense = self._barrier(sense, T)
                    if k < n - 1:
                        self._p2g_task(t, T, dt, stamp + 1)
                        sense = self._barrier(sense, T)

