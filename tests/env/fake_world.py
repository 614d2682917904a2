"""A kinematic test double of the coupled world (NOT the simulator): it implements the world
protocol of `lhd_taichi.core` with a few lines of kinematics so that the environment plumbing
(spaces, lifecycle, rewards, info, vector/rsl-rl adapters) can be tested in milliseconds and
independently of soil_mpm and vehicle. Physics tests use `lhd_taichi.world.CoupledWorld`.
"""
from __future__ import annotations

import math

import numpy as np

from lhd_common import load_drift
from lhd_taichi.measurements import Measurements


class FakeWorld:
    def __init__(self, cfg, n_envs=1, seed=None):
        self.cfg = cfg
        self.n_envs = n_envs
        self.drift = load_drift()
        self.dx = 0.32
        self.x0, self.y0 = self.drift.pile_start_x, -self.drift.half_width
        nx = int(round(self.drift.pile_depth / self.dx)) + 1
        ny = int(round(self.drift.width / self.dx)) + 1
        self.xs = self.x0 + self.dx * np.arange(nx)
        self.ys = self.y0 + self.dx * np.arange(ny)
        self.h = [np.zeros((nx, ny)) for _ in range(n_envs)]
        self.s = [dict() for _ in range(n_envs)]
        self.density = [2700.0] * n_envs
        self.force_spin = [False] * n_envs

    def reset_pile(self, i, shape, density, penetration_scaling, state=None, seed=0):
        if state is not None:
            self.h[i] = state.copy()
        else:
            X, Y = np.meshgrid(self.xs, self.ys, indexing="ij")
            skew = {"left_skewed": 0.15, "right_skewed": -0.15}.get(shape, 0.0)
            self.h[i] = np.clip((X - self.drift.pile_start_x - 1.0) * 0.7, 0, 3.0) * (1 + skew * Y)
        self.density[i] = density

    def save_pile(self, i):
        return self.h[i].copy()

    def reset_vehicle(self, i, x, y, yaw):
        self.s[i] = dict(t=0.0, x=x, y=y, yaw=yaw, v=0.0, lift=0.0, tilt=0.3, art=0.0, mass=0.0,
                         vel=np.zeros(3), work={"tilt": 0.0, "lift": 0.0, "steer": 0.0, "engine": 0.0})

    def step(self, actions, active):
        dt = self.cfg.control_dt
        for i in np.flatnonzero(active):
            s, a = self.s[i], actions[i]
            s["t"] += dt
            tip_x = s["x"] + 4.0
            surf = self._surface(i, tip_x, s["y"])
            in_pile = surf > 0.2
            s["v"] = 2.0 * a[0] * (0.3 if in_pile else 1.0)
            s["yaw"] += 0.3 * s["art"] * s["v"] * dt
            s["x"] += s["v"] * math.cos(s["yaw"]) * dt
            s["y"] += s["v"] * math.sin(s["yaw"]) * dt
            vel = np.array([0.1 * a[1], 0.2 * a[2], 0.1 * a[3]])
            s["lift"] = float(np.clip(s["lift"] + vel[0] / 0.9 * dt, 0, 1))
            s["tilt"] = float(np.clip(s["tilt"] + vel[1] / 0.6 * dt, 0, 1))
            s["art"] = float(np.clip(s["art"] + vel[2] * 4 * dt, -0.7, 0.7))
            s["vel"] = vel
            if in_pile and s["v"] > 0:
                dm = min(2000.0 * s["v"] * dt * self.density[i] / 2700.0, 20000.0 - s["mass"])
                s["mass"] += max(dm, 0.0)
                ix = int(np.clip((tip_x - self.x0) / self.dx, 0, len(self.xs) - 1))
                self.h[i][max(ix - 1, 0):ix + 2] *= 0.999
            s["work"] = {"tilt": abs(vel[1]) * 2e5 * dt, "lift": abs(vel[0]) * 4e5 * dt,
                         "steer": abs(vel[2]) * 1e5 * dt, "engine": abs(a[0]) * 2e5 * dt}

    def _surface(self, i, x, y):
        ix = int(round((x - self.x0) / self.dx)); iy = int(round((y - self.y0) / self.dx))
        if 0 <= ix < len(self.xs) and 0 <= iy < len(self.ys):
            return float(self.h[i][ix, iy])
        return 0.0

    def measure(self, i):
        s = self.s[i]
        tip = np.array([s["x"] + 4.0 * math.cos(s["yaw"]), s["y"] + 4.0 * math.sin(s["yaw"]), 0.2 + s["lift"]])
        return Measurements(
            t=s["t"], front_pos=np.array([s["x"], s["y"], 0.0]), front_yaw=s["yaw"], ground_speed=s["v"],
            articulation=s["art"], cyl_pos=np.array([s["lift"], s["tilt"], s["art"]]), cyl_vel=s["vel"].copy(),
            cyl_force=np.array([1e5, 5e4, 1e4]), lift_frac=s["lift"], tilt_frac=s["tilt"], shaft_speed=10 * s["v"],
            wheel_slip=0.5 if self.force_spin[i] else 0.0, wheel_spin=self.force_spin[i],
            wall_contact=abs(s["y"]) > self.drift.half_width - 1.5, bucket_tip=tip,
            soil_force=np.array([2e5 if self._surface(i, tip[0], tip[1]) > 0.2 else 0.0, 0, 0]),
            loaded_mass=s["mass"], work=dict(s["work"]))

    def heightmap(self, i):
        return self.h[i], self.x0, self.y0, self.dx

    def vehicle_boxes(self, i):
        s = self.s[i]
        c, sn = math.cos(s["yaw"]), math.sin(s["yaw"])
        R = np.array([[c, -sn, 0], [sn, c, 0], [0, 0, 1]])
        return [(np.array([s["x"], s["y"], 1.5]), R, np.array([2.0, 1.4, 1.2])),
                (np.array([s["x"] + 4 * c, s["y"] + 4 * sn, 0.6]), R, np.array([0.8, 1.75, 0.6]))]

    def particles(self, i):
        X, Y = np.meshgrid(self.xs, self.ys, indexing="ij")
        return np.stack([X.ravel(), Y.ravel(), self.h[i].ravel()], 1)

    def seed(self, i, seed):
        pass

    def close(self):
        pass
