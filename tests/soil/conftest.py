"""Shared small soil solver for the soil tests: one instance per test session (each
MPMSolver instance compiles its kernels), a 3 m wide test drift, dx = 0.2 m."""
import numpy as np
import pytest

from lhd_common.drift import DriftGeometry


def small_drift() -> DriftGeometry:
    return DriftGeometry(width=3.0, height=2.4, wall_height=1.8, length=4.0, pile_depth=2.0,
                         floor_friction=0.8, wall_friction=0.6)


@pytest.fixture(scope="session")
def solver():
    from soil_mpm.config import load_soil_config
    from soil_mpm.solver import MPMSolver
    cfg = load_soil_config(overrides={"resolution": {"dx": 0.2, "ppc": [2, 2, 2]},
                                      "domain": {"x_min": 0.4},
                                      "pile": {"mass": 6000.0, "settle_time": 1.0, "rest_time": 0.3}})
    return MPMSolver(n_envs=2, max_particles=8000, cfg=cfg, drift=small_drift())


@pytest.fixture()
def fresh(solver):
    """The shared solver with both environments emptied, default materials, no tool, sleeping on."""
    for e in range(solver.E):
        solver.set_material(e)  # config defaults
        solver.set_particles(e, np.zeros((0, 3)))
        solver.reset_errors(e)
    solver.disable_tool()
    solver.set_sleeping(True)
    return solver


@pytest.fixture()
def block():
    return _block


def _block(solver, lo, hi, rng=None):
    """Particles on the solver's lattice (dx/ppc) filling the box [lo, hi]."""
    sp = solver.p_spacing
    axes = [np.arange(lo[a] + sp[a] / 2, hi[a] - 1e-9, sp[a]) for a in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if rng is not None:
        g += (rng.random(g.shape) - 0.5) * 0.2 * sp
    return g
