"""Solvers lent and reused (soil_mpm/pool.py, MPMSolver.reinit): a reused solver gives a new one's results, bit
for bit, whatever was done with it before; one solver is never lent twice."""
from dataclasses import replace

import numpy as np
import pytest

from soil_mpm import pool, scenarios
from soil_mpm.tools import make_bucket

from test_zone import _settled_bed


def _run(s, block):
    """A short dig through the zone in env 0 (terrain activated, a tool, its reaction) and a settling block in
    env 1, then the tool taken away: terrain, tool, materials and history all play a part."""
    _settled_bed(s, block)
    s.set_particles(1, block(s, (2.0, -1.0, 0.0), (3.0, 1.0, 0.8)))
    s.set_tool_geometry(make_bucket(width=1.2, depth=0.8, height=0.6, thickness=0.05))
    s.set_tool_state([0.9, 0.0, 0.06], [0, 0, 0, 1], [1.2, 0, 0], env=0)
    f = [s.step(1.0 / 64).force[0].copy() for _ in range(12)]
    act = [s.active_count(0)]
    s.disable_tool(0)
    for _ in range(6):
        s.step(1.0 / 32)
        act.append(s.active_count(0))
    assert act[0] > 50, "the dig activated almost nothing: the comparison would show little"
    return [np.array(act), np.array(f)] + [s.export(e)[k] for e in range(s.E) for k in ("x", "v", "stress", "J", "state")] + [
        s.sm.to_numpy(), s.sf.to_numpy(), np.array([s.time, s.clock_lead])]


def test_reinit_forgets_everything_a_run_left(solver, block):
    """The same calls after reinit() give the same results however the solver was used before (other
    materials, sleeping off, another tool, particles, an error counted, a stress scaled). reset() alone does
    not: it keeps the materials, the tool geometry and the sleeping switch (env 1's material is set only by the
    config here, env 0's by _settled_bed)."""
    s = solver
    s.reinit()
    first = _run(s, block)
    # dirty every kind of state
    s.set_material(0, density=1500.0, friction_angle_deg=20.0, cohesion=100.0, tension_cutoff=50.0)
    s.set_material(1, youngs_modulus=6e6, penetration_force_scaling=4.0)
    s.set_tool_geometry(make_bucket(width=0.8, depth=0.5, height=0.4, thickness=0.05))
    s.set_tool_state([2.0, 0.3, 0.4], [0, 0, 0.3826834, 0.9238795], [0.5, 0.2, -0.3], [0, 0, 1.0], env=1)
    s.set_sleeping(False)
    for _ in range(5):
        s.step(1.0 / 64, damping=2.0)
    s.k_scale_stress(0, 3.0)
    s.err_esc[1] = 7
    s.reinit()
    again = _run(s, block)
    for a, b in zip(first, again):
        assert np.array_equal(a, b)
    # the check can fail: reset() alone leaves a dirtied material and the sleeping switch in place
    s.set_material(1, friction_angle_deg=20.0)
    s.reset()
    assert not all(np.array_equal(a, b) for a, b in zip(first, _run(s, block)))
    s.reinit()


def test_a_scenario_on_a_reused_solver_equals_one_on_a_new_solver(monkeypatch):
    """The first collapse builds its solver (of a class new to the pool); the second borrows that one back,
    reinitialised: the same figures and profiles to the bit, and only one solver built."""
    built = []
    orig = scenarios.MPMSolver

    class Counted(orig):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            built.append(self)

    monkeypatch.setattr(scenarios, "MPMSolver", Counted)
    kw = dict(aspect_ratio=1.0, friction_deg=30.0, dx=0.1, base_length=0.3, t_max=1.0)
    r1 = scenarios.column_collapse(**kw)
    r2 = scenarios.column_collapse(**kw)
    assert len(built) == 1, "the second study built a solver instead of borrowing the first"
    assert r1.keys() == r2.keys()
    assert r1["runout_ratio"] > 0.1  # the column did collapse
    for k in r1:
        assert np.array_equal(r1[k], r2[k], equal_nan=True), k  # (this small deposit fits no flank angle: NaN)


class _Stub:
    """Stands in for MPMSolver (the pool's logic needs no compiled solver)."""

    def __init__(self, n_envs, max_particles, cfg, drift):
        self.reinits = 0

    def reinit(self):
        self.reinits += 1


def test_a_solver_is_lent_to_one_borrower_at_a_time(solver):
    cfg, drift = solver.cfg, solver.drift
    with pytest.raises(ValueError, match="not lent by the pool"):
        pool.give_back(solver)  # the conftest built it itself
    with pool.borrowed(2, 100, cfg, drift, cls=_Stub) as a:
        with pool.borrowed(2, 100, cfg, drift, cls=_Stub) as b:
            assert a is not b
        with pool.borrowed(2, 101, cfg, drift, cls=_Stub) as other_shape:
            assert other_shape is not b
    with pool.borrowed(2, 100, cfg, drift, cls=_Stub) as c:
        assert c is a or c is b  # idle again: reused, not built
        assert c.reinits == 1
    with pytest.raises(ValueError, match="given back already"):
        pool.give_back(c)
    with pool.borrowed(2, 100, replace(cfg, preset="other"), drift, cls=_Stub) as d:
        assert d not in (a, b)  # another configuration: never lent a solver built for this one
