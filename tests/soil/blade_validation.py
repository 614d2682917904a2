"""The blade validation's check, shared by tests/soil/test_validation_blades*.py (two files so that the suite's
two pytest-xdist workers, which take whole files, each run half of the rakes)."""
from soil_mpm import scenarios


def _show(name, r):
    print(f"\n{name}: " + ", ".join(f"{k}={v:.4g}" for k, v in r.items() if isinstance(v, (int, float))))


def check_blade_against_the_fee(rake_deg: float) -> None:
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
