"""STAND-IN environments for tests and development -- NOT the loader simulation.

`ToyLoadingEnv` follows the loading-environment contract of docs/hrl.md with a few lines of made-up
dynamics, so the options trainer and `lhd eval` can run end to end in seconds:

* the pile is a 1-D height profile across the drift (bins in y), persistent across loadings; digging at y
  removes material around y; `reset_pile(pile_shape, max_generation, density, seed)` replaces it, and after
  10 loadings from a pile its profile joins the pool as generation g+1 (the paper's rule);
* one toy step stands for 0.5 s of loading; the "vehicle" has a lateral position, a penetration depth
  and a bucket fill fraction; actions are [throttle, lift, tilt, steer] in [-1, 1]; holding tilt > 0.5 for 3 steps once something is loaded is the
  end state (terminated); no end state within `max_steps` is a failed loading (truncated);
* observations are a Dict: "depth" (1, 24, 32) uint8 image, "lidar" (5,), "scalars" (8,);
  `position_observation()` is a (24, 32) uint8 image of the pile profile;
* the reward mimics the paper's shape (100 * r_p * delta-fill - energy penalty, end bonus 10 * r_p * l);
* the final step's info carries mass, duration, energy, position_error, failure, fill_fraction, flatness.

`ToyPositionAlc` is a scripted stand-in for the admittance controller (`lhd_taichi/alc.py`).
"""
from __future__ import annotations

import time

import numpy as np
import gymnasium as gym
from gymnasium import spaces

from hrl.envs import PILE_SHAPES

H, W = 24, 32
N_BINS = 16
Y_HALF = 4.5            # drift half width [m]
CAPACITY_KG = 17_500.0


def _shape_profile(shape: str) -> np.ndarray:
    y = np.linspace(-1.0, 1.0, N_BINS)
    prof = {"convex": 1.0 - 0.6 * y**2, "concave": 0.5 + 0.5 * y**2,
            "left_skewed": 0.75 - 0.45 * y, "right_skewed": 0.75 + 0.45 * y}
    if shape not in prof:
        raise ValueError(f"unknown pile_shape '{shape}' (one of {PILE_SHAPES})")
    return prof[shape].astype(np.float64)


class ToyLoadingEnv(gym.Env):
    """A stand-in loading environment (see the module docstring). Not physics."""

    metadata = {"render_modes": []}
    target_y_range = (-2.75, 2.75)
    loadings_per_generation = 10

    def __init__(self, max_steps: int = 40, energy_penalty: bool = True, sim_error_loadings=(),
                 step_delay_s: float = 0.0):
        self.max_steps = int(max_steps)
        # wall seconds slept per step: a stand-in for a slow simulator, so that a test can kill a run mid-sequence
        self.step_delay_s = float(step_delay_s)
        self.energy_penalty = bool(energy_penalty)
        # loadings (counted from 0 over the env's life) that end in a simulated simulator failure after 5 steps:
        # reward -40, truncated, `sim_error` in the final info (like lhd_taichi's soil blow-up)
        self.sim_error_loadings = set(int(i) for i in sim_error_loadings)
        self.loadings_started = 0
        self.observation_space = spaces.Dict({
            "depth": spaces.Box(0, 255, (1, H, W), np.uint8),
            "lidar": spaces.Box(0.0, 20.0, (5,), np.float32),
            "scalars": spaces.Box(-np.inf, np.inf, (8,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.position_observation_space = spaces.Box(0, 255, (H, W), np.uint8)
        self.pool: dict[int, list[np.ndarray]] = {0: [_shape_profile(s) for s in PILE_SHAPES]}
        self._np_random = np.random.default_rng(0)
        self.reset_pile(pile_shape="convex")
        self._t = None

    # ---- contract: pile control and the MPA's observation --------------------------------------------------
    def reset_pile(self, pile_shape: str | None = None, max_generation: int = 0, density: float | None = None,
                   seed: int | None = None) -> None:
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        rng = self._np_random
        if pile_shape is not None:
            self.profile, self.generation = _shape_profile(pile_shape), 0
        else:
            gens = [g for g in self.pool if g <= max_generation]
            g = int(rng.choice(gens))
            self.profile, self.generation = self.pool[g][int(rng.integers(len(self.pool[g])))].copy(), g
        self.density = float(density if density is not None else rng.uniform(2500.0, 2900.0))
        self.loadings_from_pile = 0

    def position_observation(self) -> np.ndarray:
        img = np.zeros((H, W), np.uint8)
        cols = np.clip((np.repeat(self.profile, W // N_BINS) * (H - 1) / 1.2).astype(int), 0, H - 1)
        for j, c in enumerate(cols):
            img[H - 1 - c:, j] = 80 + 10 * min(c, 17)
        return img

    # ---- Gymnasium ----------------------------------------------------------------------------------------
    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._np_random = np.random.default_rng(seed)
        options = dict(options or {})
        unknown = set(options) - {"target_y"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)} (accepted: target_y)")
        lo, hi = self.target_y_range
        self.target_y = float(options["target_y"]) if "target_y" in options else float(self._np_random.uniform(lo, hi))
        self.y = float(self._np_random.uniform(-0.3, 0.3))
        self.x, self.fill, self.tilt_hold, self._t = 0.0, 0.0, 0, 0
        self.energy, self.entry_y = 0.0, None
        self.last_action = np.zeros(4, np.float32)
        self.sim_error_now = self.loadings_started in self.sim_error_loadings
        self.loadings_started += 1
        return self._obs(), {}

    def _bin(self, y: float) -> int:
        return int(np.clip((y + Y_HALF) / (2 * Y_HALF) * N_BINS, 0, N_BINS - 1))

    def _obs(self):
        img = self.position_observation()
        c = int(np.clip((self.y + Y_HALF) / (2 * Y_HALF) * (W - 1), 0, W - 1))
        img[: int(np.clip(self.x * 4, 1, H)), c] = 255
        dy = self.target_y - self.y
        scal = np.array([self.y, self.x, self.fill, dy, *self.last_action], np.float32)
        lidar = np.array([Y_HALF - self.y, Y_HALF + self.y, 5.0 - self.x, 5.0, self.profile[self._bin(self.y)]],
                         np.float32)
        return {"depth": img[None].copy(), "lidar": lidar, "scalars": scal}

    def step(self, action):
        if self._t is None:
            raise RuntimeError("call reset() before step()")
        a = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        throttle, lift, tilt, steer = (float(v) for v in a)
        if self.step_delay_s > 0:
            time.sleep(self.step_delay_s)
        self._t += 1
        self.y = float(np.clip(self.y + 0.25 * steer * (1.0 if self.x < 1.0 else 0.2), -Y_HALF + 1.5, Y_HALF - 1.5))
        self.x = float(np.clip(self.x + 0.3 * max(throttle, 0.0) - 0.1 * max(-throttle, 0.0), 0.0, 3.0))
        r_p = 1.0 - min(abs(self.target_y - self.y) / 4.0, 1.0) ** 0.4
        d_fill = 0.0
        if self.x > 0.8:
            if self.entry_y is None:
                self.entry_y = self.y
            h = self.profile[self._bin(self.y)]
            d_fill = max(0.0, 0.12 * h * (0.5 + 0.5 * lift) * max(throttle, 0.1) * (1.0 - self.fill))
            self.fill = float(min(1.0, self.fill + d_fill))
        work = 2e4 * (abs(throttle) + 0.5 * abs(lift) + 0.5 * abs(tilt) + 0.2 * abs(steer))
        self.energy += work
        reward = 100.0 * r_p * d_fill - (1e-6 * work * 0.2 if self.energy_penalty else 0.0)
        self.tilt_hold = self.tilt_hold + 1 if (tilt > 0.5 and self.fill > 0.05) else 0
        terminated = self.tilt_hold >= 3
        truncated = (not terminated) and self._t >= self.max_steps
        self.last_action = a
        info = {"r_position": r_p, "r_fill": d_fill, "work": work}
        if self.sim_error_now and self._t >= 5:
            self.last_action = a
            info.update(self._finish_loading(failure=True), sim_error="toy simulator blow-up")
            return self._obs(), -40.0, False, True, info
        if terminated:
            reward += 10.0 * r_p * self.fill
        if terminated or truncated:
            info.update(self._finish_loading(failure=not terminated))
        return self._obs(), float(reward), bool(terminated), bool(truncated), info

    def _finish_loading(self, failure: bool) -> dict:
        b = self._bin(self.y)
        removed = self.fill * 0.35
        for j, w in ((b - 1, 0.25), (b, 0.5), (b + 1, 0.25)):
            if 0 <= j < N_BINS:
                self.profile[j] = max(0.05, self.profile[j] - removed * w * 2)
        self.loadings_from_pile += 1
        if self.loadings_from_pile == self.loadings_per_generation:
            self.pool.setdefault(self.generation + 1, []).append(self.profile.copy())
        edge = self.profile.max() - self.profile.min()
        flatness = float(np.exp(-edge**2 / 2.0 * 4.0))
        mass = self.fill * CAPACITY_KG * self.density / 2900.0
        ey = (self.entry_y if self.entry_y is not None else self.y) - self.target_y
        return {"mass": mass, "duration": self._t * 0.5, "energy": self.energy, "position_error": float(ey),
                "failure": bool(failure), "fill_fraction": self.fill, "flatness": flatness}


def make_toy_env(**kwargs) -> ToyLoadingEnv:
    return ToyLoadingEnv(**kwargs)


class ToyAlc:
    """A scripted stand-in for the admittance controller: steer to target, drive in, lift, then curl."""

    def reset(self, target_y: float) -> None:
        self.t = 0

    def act(self, obs) -> np.ndarray:
        self.t += 1
        s = obs["scalars"]
        dy, x, fill = float(s[3]), float(s[1]), float(s[2])
        steer = float(np.clip(2.0 * dy, -1, 1))
        if fill < 0.6 and self.t < 30:
            return np.array([1.0, 0.8, 0.0, steer], np.float32)
        return np.array([0.0, 0.0, 1.0, 0.0], np.float32)


def make_toy_alc(config_path: str | None = None) -> ToyAlc:
    return ToyAlc()


class KillOnce:
    """A loading controller that runs another one (default the ALC) and SIGKILLs its own process at control step
    `at_step` of the first loading it drives, once: it writes its pid to `marker` first, and does nothing where
    the marker exists. A fault injector for the Ray tests (tests/hrl/test_ray.py): a worker dying mid-loading."""

    def __init__(self, marker: str, spec: str = "alc", at_step: int = 5):
        from hrl.controllers import load_loading_controller
        self.marker, self.at_step, self.inner, self.t = marker, at_step, load_loading_controller(spec), 0

    def bind(self, env):
        if hasattr(self.inner, "bind"):
            self.inner.bind(env)
        return self

    def reset(self, target_y: float) -> None:
        self.t = 0
        self.inner.reset(target_y)

    def act(self, obs) -> np.ndarray:
        self.t += 1
        if self.t == self.at_step:
            import os
            import signal
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                fd = None
            if fd is not None:
                os.write(fd, str(os.getpid()).encode())
                os.fsync(fd)
                os.close(fd)
                os.kill(os.getpid(), signal.SIGKILL)
        return self.inner.act(obs)


def make_kill_once(marker: str) -> KillOnce:
    return KillOnce(marker)


def make_kill_once_toy(marker: str) -> KillOnce:
    """KillOnce around the toy ALC (for runs on the toy env)."""
    return KillOnce(marker, "py:hrl.testing:make_toy_alc")
