"""Blades against the fundamental earthmoving equation (../shared/reference/soil_validation.md):
real MPM cuts (soil_mpm.scenarios.blade_cutting) that can fail; figures printed with pytest -s
and kept in docs/soil_mpm.md. A module of its own so that the suite's two workers share the
validation runs (pytest-xdist distributes by file)."""
import pytest

from soil_mpm import scenarios


def _show(name, r):
    print(f"\n{name}: " + ", ".join(f"{k}={v:.4g}" for k, v in r.items() if isinstance(v, (int, float))))


@pytest.mark.parametrize("rake_deg", [90.0, 60.0, 45.0, 30.0])
def test_blade_force_within_factor_1p5_of_earthmoving_equation(rake_deg):
    """Vertical and raked blades against the FEE with the measured heap as its surcharge q
    (the cut soil rides up the blade and heaps over the wedge: without q the raked blades
    measured 2.0-2.2x, see docs/soil_mpm.md)."""
    r = scenarios.blade_cutting(width=1.0, depth=0.3, rake_deg=rake_deg, friction_deg=35.0, speed=0.3, dx=0.05)
    _show(f"blade {rake_deg:g} deg", r)
    # (inertia_fraction = rho v^2 d w / F_FEE comes from the inputs alone: reported, not checked)
    assert r["surcharge_pa"] > 0  # the heap is there and measured
    ratio = r["horizontal_force_n"] / r["fee_surcharged_horizontal_force_n"]
    assert 1 / 1.5 <= ratio <= 1.5
    fv, fv_ref = r["vertical_force_n"], r["fee_surcharged_vertical_force_n"]
    if rake_deg == 90.0:
        # the soil sliding up the rough vertical blade drags it upwards (F_v < 0, as the FEE says)
        assert fv < 0
    else:
        # a raked blade is pushed down by the soil on its face: sign and size as the FEE's
        assert fv_ref > 0 and 1 / 1.5 <= fv / fv_ref <= 1.5
