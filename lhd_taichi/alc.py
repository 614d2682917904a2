"""The admittance controller (automatic loading control, ALC) as a controller for both environments.

The form of `/work/shared/reference/baselines.md` (Marshall et al. 2008; Dobson et al. 2017):
a state machine at the agent's 16 Hz,

1. APPROACH: bucket flat and low, steer on the lateral error to the dig point, moderate throttle;
2. ENTRY  when the dig force exceeds `f_entry` and the ground speed has dropped below `v_entry`;
3. DIG:   lift velocity = clip((F - F_ref)/B + k_exit*(t - t_entry)), curl = clip(k_curl*(F - F_ref)/F_ref),
          throttle reduced while wheel slip exceeds `slip_max`;
4. EXIT   when fully curled, lifted to `exit_lift`, after `dig_time_max` or at the estimated
          payload: full curl, zero throttle, hold still (the paper's end state).

Privileged state: the controller reads `lhd_taichi.measurements.Measurements` (front-frame
pose and speed, cylinder strokes as fractions, wheel slip, the soil's reaction force on the
bucket, the target). The dig force F is the magnitude of the soil's reaction force on the
bucket, low-pass filtered (first order, `filter_hz`). Modelling shortcut: the published ALC
estimates F from the lift-cylinder pressure minus the free-space (gravity) force; our world
measures the soil wrench directly, which is that estimate without its sensor noise.

Use as the MA's controller: `alc.bind(env)` then `alc.act(obs)` (it reads
`env.unwrapped.measurements()`), or `alc.act(measurements)` directly; `alc(obs)` is `act`.
`choose_position(...)` is the MPA counterpart: the lateral position whose pile edge sticks
out farthest (the shallowest face), which also flattens the pile's edge (the MPA's s term).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any, Mapping

import numpy as np

from lhd_common.config import check_finite, load_config, require

from .measurements import Measurements

APPROACH, DIG, EXIT = "approach", "dig", "exit"


def measurements_only(env_cfg):
    """An EnvConfig for an environment the ALC alone drives: the ALC reads the privileged measurements, never
    the rendered observation, so the depth image and the lidar go unrendered (`EnvConfig.unrendered`); the
    loadings are the same to the bit (tests/env/test_coupled.py::test_unrendered_parts_read_zeros_and_change_nothing_else)."""
    from .config import UNRENDERABLE
    return replace(env_cfg, unrendered=list(UNRENDERABLE))


@dataclass
class ALCConfig:
    f_ref: float = 1.5e5            # N, target dig force (the main knob)
    b: float = 3.0e5                # N per unit lift command (admittance)
    k_exit: float = 0.08            # 1/s, lift bias growing with dig time (bias towards exiting)
    k_curl: float = 0.6             # curl command per unit relative force error
    curl_bias: float = 0.15         # curl command while digging below F_ref
    dig_throttle: float = 0.8       # throttle while digging
    approach_throttle: float = 0.6  # throttle on the approach
    slip_max: float = 0.25          # wheel slip above which throttle is reduced
    slip_throttle_factor: float = 0.4
    f_entry: float = 3.0e4          # N, dig force that marks the entry into the pile
    v_entry: float = 1.5            # m/s, ground speed below which the entry counts
    exit_lift: float = 0.6          # lift fraction that ends the dig
    exit_tilt: float = 0.95         # tilt fraction that ends the dig
    dig_time_max: float = 14.0      # s after entry
    payload_target: float = 17500.0  # kg (estimated in the world as the hull mass; 0 disables)
    approach_lift: float = 0.02     # lift fraction held on the approach (bucket on the floor)
    k_hold: float = 4.0             # P gain of the position holds (fraction error -> command)
    k_lat: float = 0.35             # rad of heading per m of lateral error
    k_heading: float = 2.0          # articulation target per rad heading error
    k_steer: float = 3.0            # steer command per rad articulation error
    max_articulation: float = 0.35  # rad
    filter_hz: float = 3.0          # Hz, first-order low pass of the dig force
    control_dt: float = 1.0 / 16.0

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.f_ref > 0 and self.b > 0, "ALC 'f_ref' and 'b' must be > 0")
        require(0 <= self.dig_throttle <= 1 and 0 <= self.approach_throttle <= 1, "ALC throttles must be in [0, 1]")
        require(0 < self.exit_lift <= 1 and 0 < self.exit_tilt <= 1, "ALC exit fractions must be in (0, 1]")
        require(self.filter_hz > 0 and self.control_dt > 0, "ALC 'filter_hz' and 'control_dt' must be > 0")
        require(self.dig_time_max > 0, "ALC 'dig_time_max' must be > 0")


def load_alc_config(source: str | Mapping[str, Any] | None = "alc", overrides: Mapping[str, Any] | None = None) -> ALCConfig:
    return load_config(ALCConfig, source, overrides)


def _clip(x: float, lo: float = -1.0, hi: float = 1.0) -> float:
    return float(min(max(x, lo), hi))


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class ALC:
    """Admittance controller. Call `reset(target_y)` (or let `bind` do it) at each loading."""

    #: the environment's observation keys it reads: none (it reads `env.measurements()`)
    observation_keys: tuple = ()

    def __init__(self, cfg: ALCConfig | Mapping[str, Any] | str | None = None, *, position_mode: str = "edge",
                 target_range: float = 2.5, seed: int | None = None):
        self.cfg = cfg if isinstance(cfg, ALCConfig) else load_alc_config(cfg if cfg is not None else "alc")
        if position_mode not in ("edge", "center", "random"):
            raise ValueError(f"ALC position_mode must be edge, center or random, got {position_mode!r}")
        self.position_mode = position_mode
        self.target_range = float(target_range)
        self._rng = np.random.default_rng(seed)
        self._env = None
        self.reset()

    # --- lifecycle --------------------------------------------------------------------
    def reset(self, target_y: float | None = None) -> None:
        self.state = APPROACH
        self.target_y = target_y
        self.f_filt = 0.0
        self.t_entry = None
        self._last_t = None
        self._last_m = None

    def bind(self, env) -> "ALC":
        """Read privileged measurements from `env.unwrapped.measurements()` in `act(obs)`."""
        self._env = env
        return self

    def __call__(self, obs) -> np.ndarray:
        return self.act(obs)

    # --- the MA controller ------------------------------------------------------------
    def act(self, obs_or_state) -> np.ndarray:
        """Action (throttle, lift, tilt, steer) in [-1, 1]^4 from Measurements (or an obs, with a bound env)."""
        if isinstance(obs_or_state, Measurements):
            m = obs_or_state
            target_y = self.target_y
        else:
            if self._env is None:
                raise ValueError("ALC.act needs Measurements, or bind(env) first to read them from the env")
            core = self._env.unwrapped
            m = core.measurements()
            target_y = core.target_y
        if target_y is None:
            raise ValueError("ALC has no target: call reset(target_y) or bind it to an env")
        c = self.cfg
        if self._last_t is not None and m.t < self._last_t - 1e-9:  # a new loading began
            self.reset(target_y)
        self._last_t = m.t
        self._last_m = m
        self.target_y = target_y
        alpha = 1.0 - math.exp(-2 * math.pi * c.filter_hz * c.control_dt)
        self.f_filt += alpha * (float(np.linalg.norm(m.soil_force)) - self.f_filt)
        F = self.f_filt

        if self.state == APPROACH and F > c.f_entry and m.ground_speed < c.v_entry:
            self.state, self.t_entry = DIG, m.t
        if self.state == DIG:
            t_dig = m.t - self.t_entry
            if (m.tilt_frac >= c.exit_tilt or m.lift_frac >= c.exit_lift or t_dig >= c.dig_time_max
                    or (c.payload_target > 0 and m.loaded_mass >= c.payload_target)):
                self.state = EXIT

        steer = self._steer(m, target_y)
        if self.state == APPROACH:
            throttle = c.approach_throttle
            lift = _clip(c.k_hold * (c.approach_lift - m.lift_frac))
            tilt = _clip(c.k_hold * (m.tilt_flat_frac - m.tilt_frac))
        elif self.state == DIG:
            t_dig = m.t - self.t_entry
            err = F - c.f_ref
            lift = _clip(err / c.b + c.k_exit * t_dig, 0.0, 1.0)
            tilt = _clip(c.curl_bias + c.k_curl * err / c.f_ref, 0.0, 1.0)
            throttle = c.dig_throttle * (c.slip_throttle_factor if m.wheel_slip > c.slip_max else 1.0)
            steer = _clip(-c.k_steer * m.articulation)  # hold straight in the pile
        else:  # EXIT: full curl, stop, hold still
            throttle, lift, tilt = 0.0, 0.0, 1.0
            steer = _clip(-c.k_steer * m.articulation) if abs(m.articulation) > 0.02 else 0.0
        return np.array([throttle, lift, tilt, steer], dtype=np.float32)

    #: the state the controller decides on, as named observation features (hrl's `ma_obs_extras`):
    #: the phase one-hot (approach, dig, exit), seconds since pile entry / 10 (0 before it), the filtered dig
    #: force / f_ref, the ground speed [m/s]. Valid after act().
    FEATURES = {"alc_phase": 3, "alc_dig_time": 1, "alc_force": 1, "alc_ground_speed": 1}

    def features(self) -> dict[str, np.ndarray]:
        m = self._last_m
        phase = np.array([self.state == APPROACH, self.state == DIG, self.state == EXIT], np.float32)
        t_dig = 0.0 if (self.t_entry is None or m is None) else (m.t - self.t_entry) / 10.0
        return {"alc_phase": phase, "alc_dig_time": np.array([t_dig], np.float32),
                "alc_force": np.array([self.f_filt / self.cfg.f_ref], np.float32),
                "alc_ground_speed": np.array([0.0 if m is None else m.ground_speed], np.float32)}

    def _steer(self, m: Measurements, target_y: float) -> float:
        c = self.cfg
        e_y = float(m.bucket_tip[1] - target_y)
        heading_des = -math.atan(c.k_lat * e_y)
        art_des = _clip(c.k_heading * _wrap(heading_des - m.front_yaw), -c.max_articulation, c.max_articulation)
        return _clip(c.k_steer * (art_des - m.articulation))

    # --- the MPA counterpart -----------------------------------------------------------
    def choose_position(self, obs=None, *, env=None, heightmap=None) -> np.ndarray:
        """The MPA action in [-1, 1] (lateral y / target_range).

        mode "edge" needs the pile heightmap: pass `heightmap=(h, x0, y0, dx)` or an env whose
        `unwrapped.heightmap()` returns it (or a bound env); "center" returns 0; "random" is uniform.
        """
        if self.position_mode == "center":
            return np.zeros(1, np.float32)
        if self.position_mode == "random":
            return self._rng.uniform(-1, 1, size=1).astype(np.float32)
        if heightmap is None:
            src = env if env is not None else self._env
            if src is None:
                raise ValueError("ALC.choose_position(mode='edge') needs heightmap=... or an env")
            heightmap = src.unwrapped.heightmap()
        y = choose_edge_position(*heightmap, y_range=self.target_range)
        return np.array([_clip(y / self.target_range if self.target_range > 0 else 0.0)], np.float32)

    def config_dict(self) -> dict:
        return asdict(self.cfg)


def choose_edge_position(h: np.ndarray, x0: float, y0: float, dx: float, y_range: float = 2.5,
                         bucket_width: float = 3.5, threshold: float = 0.15) -> float:
    """Lateral position (|y| <= y_range) where the pile's edge, averaged over a bucket width,
    lies farthest out from the face (smallest x): the most exposed material."""
    h = np.asarray(h, float)
    nx, ny = h.shape
    xs = x0 + dx * np.arange(nx)
    ys = y0 + dx * np.arange(ny)
    above = h > threshold
    edge = np.where(above.any(axis=0), xs[np.argmax(above, axis=0)], xs[-1] + dx)
    k = max(1, int(round(bucket_width / dx)))
    smooth = np.convolve(edge, np.ones(k) / k, mode="same")
    ok = np.abs(ys) <= y_range + 1e-9
    if not ok.any():
        return 0.0
    cand = np.flatnonzero(ok)
    best = cand[np.argmin(smooth[cand] + 1e-6 * np.abs(ys[cand]))]  # ties -> nearer the centre
    return float(ys[best])
