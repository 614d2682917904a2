"""The fundamental earthmoving equation against its closed-form special case."""
import math

import pytest

from soil_mpm.earthmoving import fee, passive_earth_pressure_coefficient


@pytest.mark.parametrize("phi", [20.0, 30.0, 40.0, 50.0])
def test_vertical_smooth_wall_is_coulomb_passive_pressure(phi):
    w, d, rho = 2.0, 0.5, 2000.0
    r = fee(w, d, 90.0, phi, rho)
    expected = 0.5 * rho * 9.81 * d * d * w * passive_earth_pressure_coefficient(phi)
    assert r.horizontal_force_n == pytest.approx(expected, rel=1e-3)
    assert abs(r.vertical_force_n) < 1e-6 * expected
    assert r.rupture_angle_deg == pytest.approx(45 - phi / 2, abs=0.05)


def test_cohesion_and_tool_friction_increase_resistance():
    base = fee(1.0, 0.4, 60.0, 35.0, 1800.0)
    assert fee(1.0, 0.4, 60.0, 35.0, 1800.0, cohesion_pa=5e3).force_n > base.force_n
    rough = fee(1.0, 0.4, 60.0, 35.0, 1800.0, tool_friction_deg=20.0)
    assert rough.horizontal_force_n > base.horizontal_force_n
    assert rough.vertical_force_n > 0  # a rough raked blade is pulled down


def test_bad_input_is_named():
    with pytest.raises(ValueError, match="depth"):
        fee(1.0, -0.1, 60.0, 30.0, 1800.0)
    with pytest.raises(ValueError, match="friction_deg"):
        fee(1.0, 0.1, 60.0, math.nan, 1800.0)
