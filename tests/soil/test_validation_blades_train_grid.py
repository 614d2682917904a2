"""The blade validation at the coupled world's grid (`train_fast`, dx 0.32 m): the same quasi-2D cut as
tests/soil/blade_validation.py scaled to 0.96 m (three cells), against the surcharged earthmoving equation.
The raked blades' horizontal force is checked within 1.5x; their vertical force (0.17-0.42x) and the vertical
blade (0.56x) are known defects of this grid, reported in docs/soil_mpm.md ("The blades at the train grid")."""
import pytest

from soil_mpm import scenarios


@pytest.mark.parametrize("rake_deg", [60.0, 45.0, 30.0])
def test_raked_blade_horizontal_force_at_the_train_grid_within_1p5_of_the_fee(rake_deg):
    r = scenarios.blade_cutting(width=1.0, depth=0.96, rake_deg=rake_deg, friction_deg=35.0, speed=0.3,
                                preset="train_fast", dx=0.32)
    ratio = r["horizontal_force_n"] / r["fee_surcharged_horizontal_force_n"]
    print(f"\nblade {rake_deg:g} deg at dx 0.32: F_h {r['horizontal_force_n']:.0f} N, {ratio:.3f} of the FEE with q; "
          f"F_v {r['vertical_force_n']:.0f} N, {r['vertical_force_n'] / r['fee_surcharged_vertical_force_n']:.3f}")
    assert r["surcharge_pa"] > 0
    assert 1 / 1.5 <= ratio <= 1.5
    # the soil on the raked face pushes the blade down (the FEE's sign), if too weakly at this grid
    assert r["vertical_force_n"] > 0
