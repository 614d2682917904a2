"""Gymnasium environments: `lhd/Mucking-v0` (the MA's task) and `lhd/MuckingPosition-v0` (the MPA's).

MuckingEnv: one episode is one loading. Observation Dict
  "depth"   (1, H, W) on-board depth image (float32 in [0, 1] = depth / max_range, or uint8),
  "lidar"   (n_rays,) ranges [m] in [0, max_range],
  "scalars" (4 * 11,) the per-step scalars of `lhd_taichi.measurements.SCALAR_NAMES`, scaled by
            `EnvConfig.scalar_scale`, stacked oldest first over the last four control steps.
Action Box [-1, 1]^4 = (throttle, lift, tilt, steer) target velocities (normalised; the vehicle
maps them to engine throttle and cylinder target velocities). Reward exactly the paper's (see
`lhd_taichi.rewards`), every term in `info`. Terminated at the end state (bucket tilted to its
maximum and held still), truncated at 48 s (a failed loading); the loading's summary (mass,
duration, energy, position_error, failure, fill_fraction) is in that step's info.

reset(options=...): target_y [m], pile_shape, reset_pile, generation, density [kg/m^3],
penetration_scaling, evaluation. Consecutive loadings come from the same pile (the pile persists;
the bucket is emptied as dumped and the loader returns to its start pose); a new pile is built
after `pile.loadings_per_pile` loadings or when asked.

MuckingPositionEnv: one step is one loading. Observation (1, 44, 84) fixed drift depth image;
action Box [-1, 1] -> target y = a * target_y_range; reward l * s. It runs the MA policy
(a callable obs -> action; one with a `bind(env)` method is bound to the inner MuckingEnv,
which is how the ALC gets its privileged measurements) for the whole loading.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .config import UNRENDERABLE, EnvConfig, load_env_config
from .core import N_SCALARS, LoadingCore
from .measurements import Measurements
from .sensors import DRIFT_N_ARC


def _image_space(shape, dtype: str) -> spaces.Box:
    if dtype == "uint8":
        return spaces.Box(0, 255, shape=shape, dtype=np.uint8)
    return spaces.Box(0.0, 1.0, shape=shape, dtype=np.float32)


def _make_world(cfg: EnvConfig, n_envs: int, seed: int | None):
    from .world import CoupledWorld  # heavy (taichi, pybullet): imported at construction only
    return CoupledWorld(cfg, n_envs=n_envs, seed=seed)


def _drift_mesh(world):
    v, t = world.drift.mesh(n_arc=DRIFT_N_ARC)
    return v.astype(np.float32), t.astype(np.uint32)


class MuckingEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 16}

    def __init__(self, config: str | Mapping[str, Any] | EnvConfig | None = "env",
                 overrides: Mapping[str, Any] | None = None, *, world=None, index: int = 0,
                 render_mode: str | None = None, seed: int | None = None):
        self.cfg = load_env_config(config, overrides)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.world = world if world is not None else _make_world(self.cfg, 1, seed)
        self._owns_world = world is None
        self.core = LoadingCore(self.cfg, self.world, index, _drift_mesh(self.world), rng_seed=seed)
        self.index = index
        self.observation_space = spaces.Dict({
            "depth": _image_space(self.core.ma_cam.shape, self.cfg.depth_dtype),
            "lidar": spaces.Box(0.0, self.cfg.lidar.max_range, shape=(self.core.lidar.n,), dtype=np.float32),
            "scalars": spaces.Box(-np.inf, np.inf, shape=(self.cfg.frame_stack * N_SCALARS,), dtype=np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self._needs_reset = True
        self._parked = False

    def observe_only(self, keys) -> None:
        """Render only these observation parts from now on: the others of `config.UNRENDERABLE` read zeros of their
        space (for a controller that never reads them: the ALC reads `measurements()`, a MA trained without
        the depth image). ``observe_only(self.observation_space.keys())`` renders everything again."""
        keys = set(keys)
        unknown = keys - set(self.observation_space.spaces)
        if unknown:
            raise ValueError(f"observe_only: {sorted(unknown)} are not observation keys "
                             f"({sorted(self.observation_space.spaces)})")
        self.core.unrendered = {k for k in UNRENDERABLE if k not in keys}

    # privileged access for scripted controllers (the ALC) and the MPA env
    @property
    def target_y(self) -> float:
        return self.core.target_y

    def measurements(self) -> Measurements:
        if self.core.last_m is None:
            raise RuntimeError("MuckingEnv.measurements() before reset()")
        return self.core.last_m

    def heightmap(self):
        """(h (nx, ny) [m], x0, y0, dx): the soil surface heightmap of this env's pile."""
        return self.world.heightmap(self.index)

    # --- the loading-environment contract of hrl (docs/hrl.md) -------------------------
    @property
    def target_y_range(self) -> tuple[float, float]:
        return (-self.cfg.target_y_range, self.cfg.target_y_range)

    @property
    def position_observation_space(self) -> spaces.Box:
        return _image_space(self.core.mpa_cam.shape, self.cfg.depth_dtype)

    def position_observation(self) -> np.ndarray:
        """The MPA's observation: the fixed drift camera's depth image (1, 44, 84) of drift and pile only.

        The loader is never in it: between loadings (after one ended) the loader is first parked at its
        start pose (its bucket emptied as dumped, so the soil it carries is not part of the pile), and the
        image is rendered without the vehicle. Taken with the loader still in the pile, it would hide the
        pile and leak the previous dig position."""
        if self.core.last_m is None:
            raise RuntimeError("position_observation() before reset()/reset_pile()")
        if not self.core.episode_open and not self._parked:
            self.park()
        core = self.core
        return core.mpa_cam.render(core.scene(with_vehicle=False))

    def park(self) -> None:
        """Put the loader at its start pose (bucket emptied) between loadings; the next reset() starts there."""
        self.world.reset_vehicle(self.index, self.cfg.start_x, 0.0, 0.0)
        self.core.last_m = self.world.measure(self.index)
        self._parked = True

    def reset_pile(self, pile_shape: str | None = None, max_generation: int | None = None,
                   density: float | None = None, seed: int | None = None, generation: int | None = None,
                   penetration_scaling: float | None = None) -> None:
        """Build a new pile now (the next reset() starts its first loading). With max_generation
        and no generation, the generation is drawn from the pool's 0..max_generation."""
        if seed is not None:
            self.core.seed(seed)
        if generation is None and max_generation is not None:
            shape = pile_shape
            if shape is None:
                shapes = self.cfg.pile.shapes
                shape = shapes[int(self.core.rng.integers(len(shapes)))]
            pile_shape = shape
            avail = [g for g in self.core.pool.available(shape) if g <= int(max_generation)]
            generation = int(avail[int(self.core.rng.integers(len(avail)))])
        self.core.new_pile(pile_shape, generation, density, penetration_scaling)
        self.world.reset_vehicle(self.index, self.cfg.start_x, 0.0, 0.0)
        self.core.last_m = self.world.measure(self.index)
        self._needs_reset = True
        self._parked = True

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.core.seed(seed)
            if hasattr(self.world, "seed"):
                self.world.seed(self.index, seed)
        self.core.reset(options)
        self._needs_reset = False
        self._parked = False
        return self.core.observation(), self._reset_info()

    def _reset_info(self) -> dict:
        return {"target_y": self.core.target_y, "loading_index": self.core.loadings_on_pile, **self.core.pile_info}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("MuckingEnv.step() called before reset() or after the loading ended")
        a = self._check_action(action)
        active = np.zeros(self.world.n_envs, dtype=bool)
        active[self.index] = True
        acts = np.zeros((self.world.n_envs, 4), dtype=np.float64)
        acts[self.index] = a
        self.world.step(acts, active)
        self._parked = False
        reward, term, trunc, info = self.core.after_step()
        if term or trunc:
            self._needs_reset = True
        return self.core.observation(), reward, term, trunc, info

    def _check_action(self, action) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (4,):
            raise ValueError(f"MuckingEnv action must have 4 values (throttle, lift, tilt, steer), got shape {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"MuckingEnv action must be finite, got {a}")
        return np.clip(a, -1.0, 1.0)

    def render(self):
        if self.render_mode == "rgb_array":
            d = self.core.observation()["depth"][0].astype(np.float32)
            if d.dtype == np.uint8 or self.cfg.depth_dtype == "uint8":
                d = d / 255.0
            g = (255 * (1.0 - d)).astype(np.uint8)
            return np.stack([g, g, g], axis=-1)
        return None

    def close(self):
        if self._owns_world and hasattr(self.world, "close"):
            self.world.close()


class MuckingPositionEnv(gym.Env):
    metadata = {"render_modes": []}

    def __init__(self, ma_policy: Callable[[Any], Any] | None = None,
                 config: str | Mapping[str, Any] | EnvConfig | None = "env",
                 overrides: Mapping[str, Any] | None = None, *, ma_env: MuckingEnv | None = None,
                 seed: int | None = None, episode_loadings: int | None = None):
        self.ma_env = ma_env if ma_env is not None else MuckingEnv(config, overrides, seed=seed)
        self.cfg = self.ma_env.cfg
        if ma_policy is None:
            from .alc import ALC
            ma_policy = ALC(target_range=self.cfg.target_y_range)
        if not callable(ma_policy) and not hasattr(ma_policy, "act"):
            raise TypeError("MuckingPositionEnv needs an MA policy: a callable obs -> action (or an object with act)")
        self.ma_policy = ma_policy
        #: loadings per MPA episode (default: one pile's worth, pile.loadings_per_pile)
        self.episode_loadings = int(episode_loadings or self.cfg.pile.loadings_per_pile)
        self.observation_space = _image_space(self.ma_env.core.mpa_cam.shape, self.cfg.depth_dtype)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._count = 0
        self._pending_options: dict = {}
        self._needs_reset = True

    def _policy_act(self, obs):
        fn = getattr(self.ma_policy, "act", None) or self.ma_policy
        return fn(obs)

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        super().reset(seed=seed)
        opts = dict(options or {})
        if "target_y" in opts:
            raise ValueError("MuckingPositionEnv.reset: target_y is the MPA's action, not a reset option")
        opts.setdefault("reset_pile", True)
        if seed is not None:
            self.ma_env.core.seed(seed)
            if hasattr(self.ma_env.world, "seed"):
                self.ma_env.world.seed(self.ma_env.index, seed)
        core = self.ma_env.core
        core.reset({**opts, "target_y": 0.0})  # builds the pile, vehicle at its start pose
        self._pending_options = {}
        self._count = 0
        self._needs_reset = False
        return self.ma_env.position_observation(), {**core.pile_info}

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("MuckingPositionEnv.step() called before reset() or after the episode ended")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,) or not np.isfinite(a[0]):
            raise ValueError(f"MuckingPositionEnv action must be one finite value in [-1, 1], got {action!r}")
        y = float(np.clip(a[0], -1, 1)) * self.cfg.target_y_range
        env = self.ma_env
        obs, _ = env.reset(options={"target_y": y})
        if hasattr(self.ma_policy, "bind"):
            self.ma_policy.bind(env)
        if hasattr(self.ma_policy, "reset"):
            try:
                self.ma_policy.reset(y)
            except TypeError:
                self.ma_policy.reset()
        ma_return, info = 0.0, {}
        while True:
            obs, r, term, trunc, info = env.step(self._policy_act(obs))
            ma_return += r
            if term or trunc:
                break
        l = float(info["fill_fraction"])
        reward, d, s = env.core.mpa_reward(l)
        self._count += 1
        truncated = self._count >= self.episode_loadings
        if truncated:
            self._needs_reset = True
        out = {k: info[k] for k in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction",
                                    "loading_index", "pile_shape", "generation", "density")}
        out.update({"target_y": y, "d": d, "s": s, "ma_return": ma_return})
        return env.position_observation(), float(reward), False, truncated, out

    def close(self):
        self.ma_env.close()
