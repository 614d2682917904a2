"""Engine, torque converter, gearbox and open differentials, integrated in Python every physics
step. Engine speed is the drivetrain's only state; the wheels' speeds come from PyBullet.

Signs: wheel speed > 0 rolls the machine forward. `direction` +1 selects a forward gear, -1 a
reverse gear, 0 is neutral (the converter turbine is then unloaded and no torque reaches the
wheels).
"""
from __future__ import annotations

import bisect
import math

from .config import VehicleConfig

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm


class Table:
    """Piecewise-linear interpolation, clamped at both ends (pure Python: no numpy per step)."""

    def __init__(self, xs, ys):
        self.xs, self.ys = [float(x) for x in xs], [float(y) for y in ys]

    def __call__(self, x):
        xs, ys = self.xs, self.ys
        if x <= xs[0]:
            return ys[0]
        if x >= xs[-1]:
            return ys[-1]
        i = bisect.bisect_right(xs, x)
        x0, x1 = xs[i - 1], xs[i]
        return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - x0) / (x1 - x0)


class Drivetrain:
    def __init__(self, cfg: VehicleConfig):
        e, c, d = cfg.engine, cfg.converter, cfg.drivetrain
        self.cfg = cfg
        self.torque_curve = Table([r * RPM for r in e.torque_rpm], e.torque)  # rad/s -> N m
        self.w_idle = e.idle_rpm * RPM
        self.w_max = e.max_rpm * RPM
        self.J = e.inertia
        self.tr = Table(c.speed_ratio, c.torque_ratio)
        self.cap = Table(c.speed_ratio, c.capacity)
        w_stall = c.stall_rpm * RPM
        # capacity at stall: the full-throttle engine torque at stall speed balances the pump
        self.C0 = (self.torque_curve(w_stall) - e.friction - e.friction_per_rad_s * w_stall) / (w_stall * w_stall)
        if self.C0 <= 0:
            raise ValueError("converter stall speed gives no net engine torque: check 'converter.stall_rpm'")
        self.gears = list(d.gears)
        self.reverse_gears = list(d.reverse_gears)
        self.axle = d.axle_ratio
        self.eff = d.efficiency
        self.reset()

    def reset(self):
        self.w_e = self.w_idle
        self.T_engine = 0.0     # N m, net engine (flywheel) torque delivered last step
        self.T_pump = 0.0
        self.T_turbine = 0.0
        self.speed_ratio = 0.0
        self.w_turbine = 0.0
        self._w_prev = None
        self._T_prev = 0.0

    def ratio(self, gear: int, direction: int) -> float:
        """Signed turbine-to-wheel ratio (0 in neutral)."""
        if direction == 0 or gear == 0:
            return 0.0
        gl = self.gears if direction > 0 else self.reverse_gears
        g = gl[min(gear, len(gl)) - 1]
        return direction * g * self.axle

    def _turbine_torque(self, w_t: float, w: float):
        """(pump torque, turbine torque) of the converter at turbine speed w_t, pump speed w."""
        sr = w_t / w if w > 1e-6 else 0.0
        if sr <= 1.0:
            src = max(sr, 0.0)  # a turbine driven backwards (shuttle shift) is treated as stalled
            T_p = self.C0 * self.cap(src) * w * w
            return T_p, self.tr(src) * T_p
        # overrun: the turbine drives the pump (engine braking), roles swapped, torque ratio 1
        T_p = -self.C0 * self.cap(1.0 / sr) * w_t * w_t
        return T_p, T_p

    def step(self, throttle: float, gear: int, direction: int, w_wheel_mean: float, dt: float,
             wheel_inertia: float = 0.0) -> float:
        """Advance the engine speed by dt; return the total drive torque at the wheels (N m,
        sum over the four wheels; open differentials split it equally).

        The converter couples the engine to wheels whose inertia is small when they spin (1st gear:
        explicit coupling is unstable at dt = 1/64 s). With `wheel_inertia` (sum of the four wheels'
        spin inertia, kg m^2) the wheel torque is taken semi-implicitly: linearised about the current
        speed, with the wheels' load torque estimated from the last step's torque and measured
        acceleration, and the wheels assumed to respond with their own inertia only (the
        conservative case), T = (T0 + a T_load) / (1 + a), a = k dt / J, k = -dT/dw."""
        e = self.cfg.engine
        w = self.w_e
        n = self.ratio(gear, direction)
        demand = max(min(abs(throttle), 1.0), min(max(e.idle_gain * (self.w_idle - w), 0.0), 1.0))
        T_gen = demand * self.torque_curve(w)
        T_fric = e.friction + e.friction_per_rad_s * w
        if n == 0.0:
            T_p = T_w = 0.0
            sr, w_t = 1.0, w
        else:
            w_t = n * w_wheel_mean
            sr = w_t / w if w > 1e-6 else 0.0
            T_p, T_t = self._turbine_torque(w_t, w)
            T_w = n * T_t * self.eff
            if wheel_inertia > 0.0 and self._w_prev is not None:
                h = 1e-3 * max(abs(w_wheel_mean), 1.0)
                T_h = n * self.eff * self._turbine_torque(n * (w_wheel_mean + h), w)[1]
                k = max(-(T_h - T_w) / h, 0.0)
                a = k * dt / wheel_inertia
                T_load = self._T_prev - wheel_inertia * (w_wheel_mean - self._w_prev) / dt
                T_w = (T_w + a * T_load) / (1.0 + a)
                # the engine feels the pump torque that belongs to the applied turbine torque
                tr = T_t / T_p if abs(T_p) > 1e-9 else 1.0
                T_p = T_w / (n * self.eff * tr) if abs(tr) > 1e-9 else T_p
        self._w_prev, self._T_prev = w_wheel_mean, T_w
        self.w_e = max(w + dt * (T_gen - T_fric - T_p) / self.J, 0.0)
        self.T_engine = T_gen - T_fric
        self.T_pump, self.T_turbine, self.speed_ratio, self.w_turbine = T_p, (T_w / (n * self.eff) if n else 0.0), sr, w_t
        return T_w

    @property
    def rpm(self) -> float:
        return self.w_e / RPM
