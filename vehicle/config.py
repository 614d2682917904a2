"""Typed parameters of the ScoopTram ST18 model (`configs/vehicle_st18.yaml`).

Every field documents its source: [paper] Backman et al. (2021); [approx] public data-sheet
class figures for the ST18 (about +-10 %, see ../shared/reference/scenario.md); [ours] a
modelling choice of this project. Geometry is in the vehicle frame: x forward, y left, z up,
origin on the ground below the waist (articulation) joint, machine straight and at rest.
2-D linkage points are (x, z) pairs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import List, Optional

from lhd_common.config import check_finite, load_config, require


def _positive(obj, names, prefix=""):
    for n in names:
        v = getattr(obj, n)
        require(v > 0, f"'{prefix}{n}' must be > 0, got {v}")


@dataclass
class MassConfig:
    total: float = 50000.0          # kg, operating mass [paper]
    front_frame: float = 9000.0     # kg, incl. boom/tilt cylinders, pivots [ours, split of 50 t]
    boom: float = 4200.0            # kg [ours]
    bucket: float = 6000.0          # kg, 8.6 m^3 rock bucket with lip [approx]
    wheel: float = 1100.0           # kg each, 29.5R29 tyre + rim [approx]
    rear_axle: float = 2600.0       # kg, oscillating rear axle with diff and hubs [ours]
    # rear frame mass = total - everything else (engine, transmission, cab, counterweight)
    front_axle_load_fraction: float = 0.42  # empty machine, static front-axle share [approx]

    def __post_init__(self):
        _positive(self, ["total", "front_frame", "boom", "bucket", "wheel", "rear_axle"], "mass.")
        require(0.2 < self.front_axle_load_fraction < 0.8,
                f"'mass.front_axle_load_fraction' must be in (0.2, 0.8), got {self.front_axle_load_fraction}")
        rest = self.total - (self.front_frame + self.boom + self.bucket + 4 * self.wheel + self.rear_axle)
        require(rest > 1000.0, f"'mass.total' ({self.total} kg) leaves {rest:.0f} kg for the rear frame; "
                               "it must exceed the other bodies by at least 1 t")

    @property
    def rear_frame(self) -> float:
        return self.total - (self.front_frame + self.boom + self.bucket + 4 * self.wheel + self.rear_axle)


@dataclass
class ChassisConfig:
    wheelbase: float = 4.0          # m, axle to axle, waist in the middle [approx]
    track: float = 2.25             # m, wheel centre to centre (3.0 m overall width - tyre width) [approx]
    wheel_radius: float = 0.95      # m, 29.5R29 about 1.9 m diameter [approx]
    wheel_width: float = 0.75       # m, 29.5 in section [approx]
    waist_height: float = 1.0       # m, articulation joint above ground [ours]
    rear_length: float = 5.15       # m, waist to rear bumper (11.3 m overall with the bucket) [approx]
    frame_half_width: float = 1.35  # m, rear frame collision box half width [approx]
    boom_pivot: List[float] = field(default_factory=lambda: [1.0, 2.3])   # (x, z) on the front frame [ours]
    bucket_pivot: List[float] = field(default_factory=lambda: [4.0, 0.70])  # (x, z) with the boom lowest [ours]
    boom_width: float = 2.4         # m, outer width of the two boom arms (collision box) [ours]
    articulation_limit_deg: float = 42.5   # +- [approx]
    rear_axle_oscillation_deg: float = 8.0  # +- [approx]
    boom_range_deg: float = 60.0    # boom rotation from lowest to highest [ours, gives 0.87 m lift stroke]
    bucket_range_deg: List[float] = field(default_factory=lambda: [-40.0, 45.0])  # relative to boom, + = curl [ours]

    def __post_init__(self):
        _positive(self, ["wheelbase", "track", "wheel_radius", "wheel_width", "waist_height", "rear_length",
                         "frame_half_width", "boom_width", "articulation_limit_deg", "boom_range_deg"], "chassis.")
        require(len(self.boom_pivot) == 2 and len(self.bucket_pivot) == 2,
                "'chassis.boom_pivot' and 'chassis.bucket_pivot' need two values (x, z)")
        require(len(self.bucket_range_deg) == 2 and self.bucket_range_deg[0] < 0 < self.bucket_range_deg[1],
                f"'chassis.bucket_range_deg' must be [negative, positive], got {self.bucket_range_deg}")
        require(self.articulation_limit_deg < 60, "'chassis.articulation_limit_deg' must be < 60")


@dataclass
class BucketConfig:
    """Bucket plates in the bucket link frame (origin at the boom-bucket pivot, x towards the
    cutting edge with the bucket flat, z up). Inner volume about 8.6 m^3 [approx]."""
    width: float = 3.5              # m, outer width [paper: 0.014 m = 0.4 % of the bucket width]
    back_x: float = 0.15            # m, inner face of the back plate
    floor_z: float = -0.55          # m, inner face of the floor plate
    top_z: float = 1.25             # m, top of the back plate
    lip_x: float = 2.25             # m, cutting edge
    side_top_front: List[float] = field(default_factory=lambda: [1.40, 0.85])  # (x, z) of the side plate's front top corner
    plate: float = 0.06             # m, plate thickness
    link_pin: List[float] = field(default_factory=lambda: [0.05, 0.85])  # (x, z) Z-bar link pin on the bucket [ours]

    def __post_init__(self):
        _positive(self, ["width", "plate", "lip_x", "top_z"], "bucket.")
        require(self.lip_x > self.back_x, "'bucket.lip_x' must exceed 'bucket.back_x'")
        require(self.top_z > self.floor_z, "'bucket.top_z' must exceed 'bucket.floor_z'")


@dataclass
class CylinderConfig:
    """A hydraulic cylinder group as a linear motor: F_max = n * p_relief * piston area *
    force_scale(engine rpm); |v| <= v_max * flow_scale(engine rpm)."""
    count: int = 1
    bore: float = 0.2               # m
    v_extend: float = 0.1           # m/s at rated engine speed
    v_retract: float = 0.1          # m/s at rated engine speed

    def __post_init__(self):
        require(self.count >= 1, f"cylinder 'count' must be >= 1, got {self.count}")
        _positive(self, ["bore", "v_extend", "v_retract"])

    @property
    def area(self) -> float:
        return math.pi * 0.25 * self.bore ** 2


@dataclass
class HydraulicsConfig:
    relief_pressure: float = 25.0e6  # Pa [approx, loader class]
    # force scale vs engine speed: the paper's "maximum force limited by the engine's current speed"
    force_scale_rpm: List[float] = field(default_factory=lambda: [0.0, 800.0, 1400.0, 2400.0])
    force_scale: List[float] = field(default_factory=lambda: [0.0, 0.55, 1.0, 1.0])
    # cylinder speed limit scales with pump flow ~ engine speed; 1 at rated speed [ours]
    flow_scale_rpm: List[float] = field(default_factory=lambda: [0.0, 2100.0, 2400.0])
    flow_scale: List[float] = field(default_factory=lambda: [0.0, 1.0, 1.0])
    lift: CylinderConfig = field(default_factory=lambda: CylinderConfig(2, 0.215, 0.116, 0.195))
    tilt: CylinderConfig = field(default_factory=lambda: CylinderConfig(1, 0.24, 0.38, 0.46))
    steer: CylinderConfig = field(default_factory=lambda: CylinderConfig(2, 0.13, 0.20, 0.20))
    # pins, (x, z) relative to the boom pivot on the front frame (lift_frame, tilt_frame), on the
    # boom at its lowest pose (lift_boom, zbar_*), [ours; strokes follow from them, see docs]
    lift_frame_pin: List[float] = field(default_factory=lambda: [-0.3, -1.3])
    lift_boom_pin: List[float] = field(default_factory=lambda: [1.8, -0.6])
    tilt_frame_pin: List[float] = field(default_factory=lambda: [0.3, 0.15])
    zbar_crank_pivot: List[float] = field(default_factory=lambda: [2.35, -0.45])  # on the boom, rel. boom pivot
    zbar_crank_lower: float = 0.75   # m, crank pivot to link pin
    zbar_crank_upper: float = 0.75   # m, crank pivot to tilt-cylinder pin (straight crank)
    zbar_lower_dir: List[float] = field(default_factory=lambda: [0.25, -1.0])  # crank direction at bucket angle 0
    # steering cylinders: (x, y) pins on the rear frame and front frame, left side (mirrored right)
    steer_rear_pin: List[float] = field(default_factory=lambda: [-0.9, 0.55])
    steer_front_pin: List[float] = field(default_factory=lambda: [0.9, 0.55])

    def __post_init__(self):
        require(self.relief_pressure > 0, f"'hydraulics.relief_pressure' must be > 0, got {self.relief_pressure}")
        for n in ("force_scale", "flow_scale"):
            xs, ys = getattr(self, n + "_rpm"), getattr(self, n)
            require(len(xs) == len(ys) and len(xs) >= 2, f"'hydraulics.{n}' and '{n}_rpm' need equal lengths >= 2")
            require(all(b > a for a, b in zip(xs, xs[1:])), f"'hydraulics.{n}_rpm' must increase")
            require(all(0 <= y <= 1.5 for y in ys), f"'hydraulics.{n}' values must be in [0, 1.5]")


@dataclass
class EngineConfig:
    torque_rpm: List[float] = field(default_factory=lambda: [600.0, 800.0, 1000.0, 1200.0, 1400.0, 1600.0,
                                                             1800.0, 2000.0, 2100.0, 2300.0])
    torque: List[float] = field(default_factory=lambda: [700.0, 1100.0, 1450.0, 1800.0, 2000.0, 1950.0,
                                                         1800.0, 1500.0, 1365.0, 0.0])  # N m [approx: ~300 kW @ 2100 rpm, 2000 N m @ 1400]
    idle_rpm: float = 800.0         # [approx]
    max_rpm: float = 2300.0         # high idle, governor cut-off [approx]
    rated_rpm: float = 2100.0       # [approx]
    inertia: float = 3.5            # kg m^2, engine + flywheel + converter pump [approx]
    friction: float = 60.0          # N m, constant part of the internal drag [ours]
    friction_per_rad_s: float = 0.25  # N m s [ours]
    idle_gain: float = 0.05         # idle governor: demand per rad/s below idle [ours]

    def __post_init__(self):
        require(len(self.torque_rpm) == len(self.torque) and len(self.torque) >= 2,
                "'engine.torque' and 'engine.torque_rpm' need equal lengths >= 2")
        require(all(b > a for a, b in zip(self.torque_rpm, self.torque_rpm[1:])), "'engine.torque_rpm' must increase")
        require(all(t >= 0 for t in self.torque), "'engine.torque' values must be >= 0")
        require(0 < self.idle_rpm < self.rated_rpm <= self.max_rpm,
                "engine speeds must satisfy 0 < idle_rpm < rated_rpm <= max_rpm")
        _positive(self, ["inertia"], "engine.")


@dataclass
class ConverterConfig:
    """Torque converter: pump torque = capacity(SR) * C_stall * w_pump^2, turbine torque =
    torque_ratio(SR) * pump torque, SR = w_turbine / w_pump."""
    stall_rpm: float = 1900.0       # engine speed at converter stall with full throttle [approx]
    speed_ratio: List[float] = field(default_factory=lambda: [0.0, 0.4, 0.6, 0.8, 0.9, 0.95, 1.0])
    torque_ratio: List[float] = field(default_factory=lambda: [2.6, 1.96, 1.64, 1.1, 1.0, 1.0, 1.0])
    capacity: List[float] = field(default_factory=lambda: [1.0, 1.0, 0.95, 0.8, 0.55, 0.3, 0.0])

    def __post_init__(self):
        n = len(self.speed_ratio)
        require(n >= 2 and len(self.torque_ratio) == n and len(self.capacity) == n,
                "'converter.speed_ratio', 'torque_ratio' and 'capacity' need equal lengths >= 2")
        require(self.speed_ratio[0] == 0.0 and self.speed_ratio[-1] == 1.0,
                "'converter.speed_ratio' must run from 0 to 1")
        require(all(b > a for a, b in zip(self.speed_ratio, self.speed_ratio[1:])), "'converter.speed_ratio' must increase")
        require(self.capacity[-1] == 0.0, "'converter.capacity' must be 0 at speed ratio 1")
        require(all(t > 0 for t in self.torque_ratio), "'converter.torque_ratio' values must be > 0")


@dataclass
class DrivetrainConfig:
    gears: List[float] = field(default_factory=lambda: [6.23, 3.47, 1.98, 1.165])  # gearbox ratios, 1st..4th [ours, fitted to top speeds]
    reverse_gears: List[float] = field(default_factory=lambda: [6.23, 3.47, 1.98, 1.165])  # [approx: 4 reverse like forward]
    axle_ratio: float = 26.0        # differential x planetary hub reduction [approx]
    efficiency: float = 0.90        # gearbox + axles mechanical efficiency (on drive torque) [approx]
    rolling_resistance: float = 0.02  # coefficient on a mine floor [approx]
    top_speed_kmh: List[float] = field(default_factory=lambda: [5.0, 8.9, 15.1, 24.0])  # per forward gear [approx data-sheet class]
    wheel_damping: float = 50.0     # N m s, bearings/driveline viscous drag per wheel [ours]

    def __post_init__(self):
        require(len(self.gears) >= 1, "'drivetrain.gears' must list at least one forward gear ratio")
        require(len(self.reverse_gears) >= 1, "'drivetrain.reverse_gears' must list at least one reverse gear ratio")
        require(all(g > 0 for g in self.gears + self.reverse_gears), "gear ratios must be > 0")
        require(len(self.top_speed_kmh) == len(self.gears), "'drivetrain.top_speed_kmh' needs one value per forward gear")
        _positive(self, ["axle_ratio", "efficiency"], "drivetrain.")
        require(self.efficiency <= 1.0, "'drivetrain.efficiency' must be <= 1")


@dataclass
class TyreConfig:
    stiffness: float = 2.0e6        # N/m, vertical per tyre [approx 29.5R29 class]
    damping: float = 5.0e4          # N s/m [ours, ~0.5 of critical on the 1.1 t wheel]
    friction: float = 1.0           # PyBullet multiplies it with the floor's friction [ours]

    def __post_init__(self):
        _positive(self, ["stiffness", "damping"], "tyre.")
        require(self.friction >= 0, "'tyre.friction' must be >= 0")


@dataclass
class SensorConfig:
    lidar_angles_deg: List[float] = field(default_factory=lambda: [-60.0, -30.0, 0.0, 30.0, 60.0])  # + = left
    lidar_origin: List[float] = field(default_factory=lambda: [1.2, 0.0, 2.9])  # on the front frame, rel. waist on ground
    lidar_range: float = 40.0       # m
    slip_threshold: float = 0.3     # |slip| above which a wheel counts as spinning [ours]
    slip_min_speed: float = 0.3     # m/s, max(|w r|, |v|) below which slip is not flagged [ours]

    def __post_init__(self):
        require(len(self.lidar_angles_deg) >= 1, "'sensors.lidar_angles_deg' needs at least one ray")
        require(len(self.lidar_origin) == 3, "'sensors.lidar_origin' needs (x, y, z)")
        _positive(self, ["lidar_range", "slip_threshold"], "sensors.")


@dataclass
class VehicleConfig:
    dt: float = 1.0 / 64.0          # s, physics step (16 Hz control x 4) [ours; paper 0.02 s]
    solver_iterations: int = 30     # PyBullet constraint solver iterations [ours: motors track within ~2 % under load]
    gravity: float = 9.81
    start_pose: List[float] = field(default_factory=lambda: [10.0, 0.0, 0.0])  # x, y (waist), yaw [rad]
    start_noise: List[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])  # uniform +- on x, y, yaw per reset(seed)
    start_boom_deg: float = 6.0     # boom angle at reset (0 = lowest: bucket floor near the ground) [ours]
    start_bucket_deg: float = 5.0   # bucket angle at reset, relative to the boom, + = curl [ours]
    mass: MassConfig = field(default_factory=MassConfig)
    chassis: ChassisConfig = field(default_factory=ChassisConfig)
    bucket: BucketConfig = field(default_factory=BucketConfig)
    hydraulics: HydraulicsConfig = field(default_factory=HydraulicsConfig)
    engine: EngineConfig = field(default_factory=EngineConfig)
    converter: ConverterConfig = field(default_factory=ConverterConfig)
    drivetrain: DrivetrainConfig = field(default_factory=DrivetrainConfig)
    tyre: TyreConfig = field(default_factory=TyreConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)

    def __post_init__(self):
        check_finite(self)
        require(0 < self.dt <= 0.02, f"'dt' must be in (0, 0.02] s, got {self.dt}")
        require(self.solver_iterations >= 1, f"'solver_iterations' must be >= 1, got {self.solver_iterations}")
        require(len(self.start_pose) == 3 and len(self.start_noise) == 3,
                "'start_pose' and 'start_noise' need (x, y, yaw)")


def load_vehicle_config(source="vehicle_st18.yaml", overrides=None) -> VehicleConfig:
    """The ST18 parameters; `overrides` is a (nested) mapping merged over the file."""
    return load_config(VehicleConfig, source, overrides)
