"""Validation of the soil model against the known answers of
../shared/reference/soil_validation.md. Each test runs a real MPM experiment
(soil_mpm.scenarios) and can fail; the measured figures are printed (pytest -s) and kept in
docs/soil_mpm.md.
"""
import math

import pytest

from soil_mpm import scenarios


def _show(name, r):
    print(f"\n{name}: " + ", ".join(f"{k}={v:.4g}" for k, v in r.items() if isinstance(v, (int, float))))


# "train_fast": the coupled world's lattice (4 particles a cell, checkerboard) at the same dx; all of this file and
# the blade files pass on it too (docs/soil_mpm.md, "The train_fast preset"), this one is kept in the suite
@pytest.mark.parametrize("preset", ["fidelity", "train_fast"])
def test_hydrostatic_layer_stress_is_rho_g_z_within_5_percent(preset):
    r = scenarios.hydrostatic(height=1.6, dx=0.1, preset=preset)
    _show(f"hydrostatic ({preset})", r)
    assert len(r["sigma_zz_pa"]) >= 8
    assert r["max_rel_error"] < 0.05
    # the bottom of the layer carries (close to) the whole column's weight
    assert r["sigma_zz_pa"].max() > 0.8 * 2700 * 9.81 * 1.6 * 0.95 * 0.8


@pytest.fixture(scope="module")
def collapses():
    return {a: scenarios.column_collapse(a, friction_deg=30.0, dx=0.05, base_length=0.5) for a in (1.0, 2.0)}


@pytest.mark.parametrize("a", [1.0, 2.0])
def test_column_collapse_runout_follows_quasi_2d_law(collapses, a):
    r = collapses[a]
    _show(f"column collapse a={a}", r)
    assert r["mass_conserved"]
    # Lube et al. 2005 quasi-2D: (L_inf - L0)/L0 ~ 1.2 a for a < ~2.5; a plastic continuum
    # with phi ~ 30 deg should land within a few tens of percent
    assert r["runout_ratio"] == pytest.approx(1.2 * a, rel=0.35)


def test_taller_columns_run_out_further_and_lose_more_height(collapses):
    assert collapses[2.0]["runout_ratio"] > 1.5 * collapses[1.0]["runout_ratio"]
    assert collapses[2.0]["final_height_ratio"] < collapses[1.0]["final_height_ratio"] < 1.0


def test_angle_of_repose_close_to_and_not_above_friction_angle():
    phi = 30.0
    r = scenarios.repose(phi, dx=0.05, height=0.5)
    _show("repose", r)
    assert math.isfinite(r["angle_deg"])
    assert phi - 7.0 <= r["angle_deg"] <= phi + 1.0
