"""lhd_taichi: the coupled loader world, sensors, environments and the `lhd` command line.

Importing registers the Gymnasium ids `lhd/Mucking-v0` and `lhd/MuckingPosition-v0`; it stays
light (no Taichi, PyBullet or Open3D import, no `ti.init`): the world is built when an
environment is constructed.
"""
from __future__ import annotations

import gymnasium as _gym

__all__ = ["register_envs"]


def register_envs() -> None:
    reg = _gym.envs.registration.registry
    if "lhd/Mucking-v0" not in reg:
        _gym.register(id="lhd/Mucking-v0", entry_point="lhd_taichi.envs:MuckingEnv")
    if "lhd/MuckingPosition-v0" not in reg:
        _gym.register(id="lhd/MuckingPosition-v0", entry_point="lhd_taichi.envs:MuckingPositionEnv")


register_envs()
