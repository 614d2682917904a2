"""What the coupled world measures for one environment after a control step.

The environments build their observations and rewards from it; the admittance controller
(`lhd_taichi.alc`) reads it as privileged state through `env.unwrapped.measurements()`.
SI units; world frame (z up, x towards the face, y lateral). "Front frame" = the loader's
front (bucket) body, x forward.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCALAR_NAMES = (
    "lift_pos", "tilt_pos", "steer_pos",          # cylinder strokes [m]
    "lift_vel", "tilt_vel", "steer_vel",          # cylinder velocities [m/s]
    "lift_force", "tilt_force", "steer_force",    # cylinder forces [N]
    "shaft_speed",                                # centre shaft angular speed [rad/s]
    "lateral_error",                              # bucket tip y - target y [m]
)


@dataclass
class Measurements:
    t: float = 0.0                                  # s since the loading began
    front_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))   # front frame origin, world [m]
    front_yaw: float = 0.0                          # rad, heading of the front frame
    ground_speed: float = 0.0                       # m/s, forward speed of the front frame
    articulation: float = 0.0                       # rad, waist angle (+ = front turned left)
    cyl_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))     # lift, tilt, steer strokes [m]
    cyl_vel: np.ndarray = field(default_factory=lambda: np.zeros(3))     # [m/s]
    cyl_force: np.ndarray = field(default_factory=lambda: np.zeros(3))   # [N]
    lift_frac: float = 0.0                          # 0 = boom fully lowered, 1 = fully raised
    tilt_frac: float = 0.0                          # 0 = bucket fully dumped, 1 = fully curled (tilted back)
    tilt_flat_frac: float = 0.3                     # tilt_frac at which the bucket floor is level
    shaft_speed: float = 0.0                        # rad/s
    wheel_slip: float = 0.0                         # max over wheels of 1 - v/(omega r), 0 when rolling
    wheel_spin: bool = False                        # any wheel spinning (the paper's W = 0)
    wall_contact: bool = False                      # any vehicle body touching a drift wall (C = 0)
    bucket_tip: np.ndarray = field(default_factory=lambda: np.zeros(3))  # middle of the cutting edge [m]
    soil_force: np.ndarray = field(default_factory=lambda: np.zeros(3))  # soil reaction on the bucket [N]
    loaded_mass: float = 0.0                        # kg inside the bucket's convex hull
    work: dict = field(default_factory=lambda: {"tilt": 0.0, "lift": 0.0, "steer": 0.0, "engine": 0.0})  # J this step

    def scalars(self, target_y: float) -> np.ndarray:
        """The per-step scalar observation, in SCALAR_NAMES order (SI, unscaled)."""
        return np.concatenate([self.cyl_pos, self.cyl_vel, self.cyl_force,
                               [self.shaft_speed, self.bucket_tip[1] - target_y]]).astype(np.float64)

    def check_finite(self) -> None:
        for k in ("front_pos", "cyl_pos", "cyl_vel", "cyl_force", "bucket_tip", "soil_force"):
            if not np.all(np.isfinite(getattr(self, k))):
                raise FloatingPointError(f"world measurement '{k}' is not finite: {getattr(self, k)}")
        for k in ("t", "front_yaw", "ground_speed", "shaft_speed", "loaded_mass", "lift_frac", "tilt_frac"):
            if not np.isfinite(getattr(self, k)):
                raise FloatingPointError(f"world measurement '{k}' is not finite: {getattr(self, k)}")
        for k, v in self.work.items():
            if not np.isfinite(v):
                raise FloatingPointError(f"world measurement 'work[{k}]' is not finite: {v}")
