"""Blades against the fundamental earthmoving equation (../shared/reference/soil_validation.md):
real MPM cuts (soil_mpm.scenarios.blade_cutting) that can fail; figures printed with pytest -s
and kept in docs/soil_mpm.md. The check is tests/soil/blade_validation.py's; the rakes are split
over two files (this one: 45 and 30 degrees) so that the suite's two workers share the runs (pytest-xdist
distributes by file)."""
import pytest

from blade_validation import check_blade_against_the_fee


@pytest.mark.parametrize("rake_deg", [45.0, 30.0])
def test_blade_force_within_factor_1p5_of_earthmoving_equation(rake_deg):
    check_blade_against_the_fee(rake_deg)
