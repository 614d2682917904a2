"""The joystick deadband of the throttle, lift and tilt commands (lhd_taichi.world.apply_deadband)."""
import numpy as np
import pytest

from lhd_common.config import ConfigError
from lhd_taichi.config import load_env_config
from lhd_taichi.world import apply_deadband


def test_deadband_zeroes_small_commands_and_keeps_full_range():
    a = np.array([-1.0, -0.05, -0.02, 0.0, 0.03, 0.05, 0.525, 1.0])
    out = apply_deadband(a.copy(), 0.05)
    assert np.allclose(out, [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 1.0])
    assert np.all(np.diff(apply_deadband(np.linspace(-1, 1, 101), 0.05)) >= 0)  # monotone
    assert np.array_equal(apply_deadband(a.copy(), 0.0), a)


def test_deadband_config_is_checked():
    assert load_env_config("env").command_deadband == pytest.approx(0.05)
    with pytest.raises(ConfigError, match="command_deadband"):
        load_env_config("env", {"command_deadband": 0.7})
