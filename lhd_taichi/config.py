"""Typed configuration of the coupled world and the two environments.

Read with `load_env_config("env_train")` (a YAML in `configs/`, a path or a mapping) and
validated in `__post_init__`; an unknown key or an impossible value raises
`lhd_common.ConfigError` naming it. SI units throughout.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from lhd_common.config import check_finite, load_config, require

PILE_SHAPES = ("convex", "concave", "left_skewed", "right_skewed")


@dataclass
class CameraConfig:
    """A pinhole depth camera. Pose: position (m) and (yaw, pitch) in degrees, pitch > 0 looks down.

    For the on-board camera the pose is relative to the loader's front frame (x forward,
    y left, z up); for the drift camera it is in the world frame.
    """
    width: int = 84
    height: int = 44
    hfov_deg: float = 90.0
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 3.0])
    yaw_deg: float = 0.0
    pitch_deg: float = 20.0
    max_range: float = 20.0          # m; farther (or no hit) reads as max_range
    include_vehicle: bool = True     # render the vehicle's boxes where visible

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.width >= 4 and self.height >= 4, f"camera resolution must be >= 4x4, got {self.width}x{self.height}")
        require(0 < self.hfov_deg < 170, f"camera 'hfov_deg' must be in (0, 170), got {self.hfov_deg}")
        require(len(self.position) == 3, "camera 'position' needs 3 values")
        require(self.max_range > 0, f"camera 'max_range' must be > 0, got {self.max_range}")


@dataclass
class LidarConfig:
    """1D lidar with rays in the horizontal plane of the front frame (paper: five rays)."""
    angles_deg: list[float] = field(default_factory=lambda: [-60.0, -30.0, 0.0, 30.0, 60.0])
    position: list[float] = field(default_factory=lambda: [1.2, 0.0, 2.9])   # front frame (waist on the ground), m
    max_range: float = 40.0

    def __post_init__(self) -> None:
        check_finite(self)
        require(len(self.angles_deg) >= 1, "lidar needs at least one ray")
        require(len(self.position) == 3, "lidar 'position' needs 3 values")
        require(self.max_range > 0, f"lidar 'max_range' must be > 0, got {self.max_range}")


@dataclass
class RewardConfig:
    w1: float = 100.0                 # [paper]
    w2: float = 1e-6                  # J^-1 [paper]
    energy_penalty: bool = True       # controller C of the paper: False
    position_scale: float = 4.0       # m, r_p = 1 - min(dx / scale, 1)^exponent [paper]
    position_exponent: float = 0.4    # [paper]
    end_bonus: float = 10.0           # r_T = end_bonus * r_p * l_T [paper]
    engine_work_divisor: float = 5.0  # p_w = p_tilt + p_lift + p_steer + p_engine / 5 [paper]
    mpa_d0: float = math.sqrt(2.0)    # m, s = exp(-d^2 / d0^2) [paper]

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.w1 >= 0 and self.w2 >= 0, "reward weights must be >= 0")
        require(self.position_scale > 0 and self.mpa_d0 > 0, "reward length scales must be > 0")
        require(self.engine_work_divisor > 0, "'engine_work_divisor' must be > 0")


@dataclass
class PileConfig:
    """Per-pile randomisation and the loading lifecycle [paper]."""
    density: float = 2700.0                       # kg/m^3 nominal
    density_perturbation: float = 200.0           # uniform +- [paper]
    eval_density: float = 2900.0                  # evaluation mode: the upper limit [paper]
    penetration_scaling: list[float] = field(default_factory=lambda: [5.0, 8.0])  # uniform range [paper]
    loadings_per_pile: int = 10                   # reset the pile after this many loadings (curriculum 10/15/20)
    generation_every: int = 10                    # after this many loadings save the pile as generation g+1 [paper]
    max_generation: int = 0                       # random reset draws generations 0..max_generation (curriculum 0..2)
    shapes: list[str] = field(default_factory=lambda: list(PILE_SHAPES))
    pool_dir: str = ""                            # where generations are saved; "" = in memory only
    pool_size: int = 8                            # piles kept per (shape, generation) in memory (oldest dropped)
    toe_x: float = 0.0                            # m, toe of the initial piles; 0 = the drift's pile start (x = 21)

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.density > 0 and self.eval_density > 0, "pile densities must be > 0")
        require(0 <= self.density_perturbation < self.density, "'density_perturbation' must be in [0, density)")
        require(len(self.penetration_scaling) == 2 and 0 < self.penetration_scaling[0] <= self.penetration_scaling[1],
                f"'penetration_scaling' must be [lo, hi] with 0 < lo <= hi, got {self.penetration_scaling}")
        require(self.loadings_per_pile >= 1 and self.generation_every >= 1, "loading counts must be >= 1")
        require(self.max_generation >= 0, "'max_generation' must be >= 0")
        require(self.pool_size >= 1, f"pile 'pool_size' must be >= 1, got {self.pool_size}")
        require(self.toe_x >= 0, f"pile 'toe_x' must be >= 0 (0 = the drift's pile start), got {self.toe_x}")
        for s in self.shapes:
            require(s in PILE_SHAPES, f"unknown pile shape '{s}' (known: {', '.join(PILE_SHAPES)})")


#: MA observation parts that can go unrendered (the scalars are always computed)
UNRENDERABLE = ("depth", "lidar")


@dataclass
class EnvConfig:
    """The coupled world and the Mucking / MuckingPosition environments."""
    preset: str = "train_fast"            # soil_mpm resolution preset (configs/soil.yaml presets; docs/soil_mpm.md)
    control_dt: float = 1.0 / 16.0        # s, 16 Hz [paper]
    physics_dt: float = 1.0 / 128.0       # s, PyBullet + soil step (paper: 0.02 s; must divide control_dt;
                                          # 1/64 s: the explicit coupling is unstable, docs/lhd_taichi.md §1)
    max_duration: float = 48.0            # s, no end state by then = failed loading [paper]
    capacity: float = 17500.0             # kg, fill fraction l = mass / capacity [paper]
    frame_stack: int = 4                  # scalar observations stacked over the last 4 control steps [paper]
    evaluation: bool = False              # density at the upper limit (2900 kg/m^3)
    target_y_range: float = 2.5           # m, |target y| <= this (drift half width - half bucket - margin)
    start_x: float = 10.0                 # m, the loader's start position (front frame) on the centre line
    end_tilt_fraction: float = 0.97       # bucket "fully tilted": tilt stroke fraction >= this
    end_hold_time: float = 0.25           # s, held still for this long
    end_still_speed: float = 0.05         # m/s (cylinders, vehicle) below which the bucket counts as still
    depth_dtype: str = "float32"          # "float32" in [0, 1] or "uint8" in [0, 255]
    # MA observation parts not rendered ("depth", "lidar"): returned as zeros of their space, for controllers
    # that read neither (the ALC reads the privileged measurements; a MA that excludes them). Rendering the
    # surface, the depth image and the lidar was 17 % of an ALC loading's time (py-spy, 17 Dec).
    unrendered: list[str] = field(default_factory=list)
    # joystick deadband of the throttle, lift and tilt commands (|a| below it is 0, the rest rescaled to [0, 1]):
    # as on real machine controls, a near-zero command holds; without it a learned policy's -0.02 throttle at
    # the end state crept the 50 t machine backwards and it never held still (docs/results.md)
    command_deadband: float = 0.05
    scalar_scale: list[float] = field(default_factory=lambda: [
        1.0, 1.0, 1.0,          # lift, tilt, steer cylinder strokes (m)
        10.0, 10.0, 10.0,       # cylinder velocities (m/s) -> x10
        1e-6, 1e-6, 1e-6,       # cylinder forces (N) -> MN
        0.01,                   # centre shaft speed (rad/s) -> x0.01
        0.25,                   # lateral distance bucket tip - target (m) -> /4 m
    ])
    ma_camera: CameraConfig = field(default_factory=lambda: CameraConfig(
        width=64, height=36, hfov_deg=90.0, position=[0.5, 0.0, 2.9], pitch_deg=20.0, max_range=20.0))
    mpa_camera: CameraConfig = field(default_factory=lambda: CameraConfig(
        width=84, height=44, hfov_deg=70.0, position=[16.0, 0.0, 4.0], pitch_deg=18.0, max_range=20.0,
        include_vehicle=True))
    lidar: LidarConfig = field(default_factory=LidarConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    pile: PileConfig = field(default_factory=PileConfig)
    soil_overrides: dict[str, Any] = field(default_factory=dict)     # handed to soil_mpm's config
    vehicle_overrides: dict[str, Any] = field(default_factory=dict)  # handed to vehicle's config

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.control_dt > 0 and self.physics_dt > 0, "time steps must be > 0")
        n = self.control_dt / self.physics_dt
        require(abs(n - round(n)) < 1e-6 and round(n) >= 1,
                f"'physics_dt' ({self.physics_dt}) must divide 'control_dt' ({self.control_dt})")
        require(self.physics_dt <= 0.02 + 1e-12, f"'physics_dt' must be <= 0.02 s (the paper's step), got {self.physics_dt}")
        require(self.max_duration > self.control_dt, "'max_duration' must exceed one control step")
        require(self.capacity > 0, "'capacity' must be > 0")
        require(self.frame_stack >= 1, "'frame_stack' must be >= 1")
        require(0.0 <= self.command_deadband < 0.5, f"'command_deadband' must be in [0, 0.5), got {self.command_deadband}")
        require(self.target_y_range >= 0, "'target_y_range' must be >= 0")
        require(0 < self.end_tilt_fraction <= 1, "'end_tilt_fraction' must be in (0, 1]")
        require(self.depth_dtype in ("float32", "uint8"), f"'depth_dtype' must be float32 or uint8, got {self.depth_dtype}")
        bad = [k for k in self.unrendered if k not in UNRENDERABLE]
        require(not bad, f"'unrendered' holds {bad}: only {list(UNRENDERABLE)} can go unrendered")
        require(len(self.scalar_scale) == 11, f"'scalar_scale' needs 11 values, got {len(self.scalar_scale)}")

    @property
    def physics_steps_per_control(self) -> int:
        return int(round(self.control_dt / self.physics_dt))

    @property
    def max_steps(self) -> int:
        return int(math.ceil(self.max_duration / self.control_dt - 1e-9))


def load_env_config(source: str | Mapping[str, Any] | EnvConfig | None = "env",
                    overrides: Mapping[str, Any] | None = None) -> EnvConfig:
    """EnvConfig from a config name/path/mapping (default `configs/env.yaml`) plus overrides."""
    if isinstance(source, EnvConfig):
        if not overrides:
            return source
        from dataclasses import asdict
        return load_config(EnvConfig, asdict(source), overrides)
    return load_config(EnvConfig, source, overrides)
