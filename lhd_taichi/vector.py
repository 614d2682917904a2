"""Batched environments: N MuckingEnv slots in one world (one soil solver with a leading
environment axis, N PyBullet clients), stepped together.

`MuckingVectorEnv` is a `gymnasium.vector.VectorEnv` with SAME_STEP autoreset: when a slot's
loading ends, the returned observation is already the next loading's first one, and the
ending step's observation and info are in `info["final_obs"]` / `info["final_info"]` (masked by
`info["_final_obs"]`). `RslRlVecEnv` wraps it for rsl-rl 5.x: TensorDict observations of
groups "depth" (N, 1, H, W), "lidar" (N, 5), "scalars" (N, 44) and "policy" (lidar + scalars
concatenated), `step` auto-resets and returns extras with "time_outs" (truncations) and
"final_observations" (the true last observations of the slots that ended, as a TensorDict)
plus "final_mask"; "log" carries the mean loading metrics of the slots that ended.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import EnvConfig, load_env_config
from .envs import MuckingEnv, _make_world
from .profiling import profiler_of


class MuckingVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, config: str | Mapping[str, Any] | EnvConfig | None = "env",
                 overrides: Mapping[str, Any] | None = None, *, seed: int | None = None, world=None):
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.cfg = load_env_config(config, overrides)
        self.world = world if world is not None else _make_world(self.cfg, self.num_envs, seed)
        self.envs = [MuckingEnv(self.cfg, world=self.world, index=i,
                                seed=None if seed is None else seed + i) for i in range(self.num_envs)]
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._started = False

    def _stack(self, obs_list):
        return {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}

    def reset(self, *, seed: int | list[int] | None = None, options: Mapping[str, Any] | None = None):
        seeds = seed if isinstance(seed, (list, tuple)) else [None if seed is None else seed + i for i in range(self.num_envs)]
        if len(seeds) != self.num_envs:
            raise ValueError(f"reset: {len(seeds)} seeds for {self.num_envs} envs")
        obs, infos = [], {}
        for i, e in enumerate(self.envs):
            o, inf = e.reset(seed=seeds[i], options=options)
            obs.append(o)
            infos = self._add_info(infos, inf, i)
        self._started = True
        return self._stack(obs), infos

    def step(self, actions):
        if not self._started:
            raise RuntimeError("MuckingVectorEnv.step() before reset()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, 4) or not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be a finite ({self.num_envs}, 4) array, got shape {a.shape}")
        a = np.clip(a, -1.0, 1.0)
        self.world.step(a, np.ones(self.num_envs, dtype=bool))
        obs, rew, term, trunc, infos = [], np.zeros(self.num_envs), np.zeros(self.num_envs, bool), np.zeros(self.num_envs, bool), {}
        for i, e in enumerate(self.envs):
            r, te, tr, inf = e.core.after_step()
            o = e.core.observation()
            rew[i], term[i], trunc[i] = r, te, tr
            if te or tr:
                infos = self._add_info(infos, {"final_obs": o, "final_info": inf}, i)
                with profiler_of(self.world)("reset"):
                    o, inf = e.reset()
            obs.append(o)
            infos = self._add_info(infos, inf, i)
        return self._stack(obs), rew, term, trunc, infos

    def close_extras(self, **kwargs):
        if hasattr(self.world, "close"):
            self.world.close()


class RslRlVecEnv:
    """rsl-rl 5.x `VecEnv` over MuckingVectorEnv (duck-typed and registered as a virtual subclass)."""

    def __init__(self, venv: MuckingVectorEnv, device: str = "cpu"):
        import torch
        self._torch = torch
        self.venv = venv
        self.num_envs = venv.num_envs
        self.num_actions = 4
        self.max_episode_length = venv.cfg.max_steps
        self.device = device
        self.cfg = venv.cfg
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=device)
        self._obs, _ = venv.reset()

    def _td(self, obs: Mapping[str, np.ndarray]):
        from tensordict import TensorDict
        t = self._torch
        depth = t.as_tensor(np.asarray(obs["depth"]), device=self.device).float()
        if self.venv.cfg.depth_dtype == "uint8":
            depth = depth / 255.0
        lidar = t.as_tensor(np.asarray(obs["lidar"]), dtype=t.float32, device=self.device)
        scal = t.as_tensor(np.asarray(obs["scalars"]), dtype=t.float32, device=self.device)
        n = depth.shape[0]
        return TensorDict({"depth": depth, "lidar": lidar, "scalars": scal,
                           "policy": t.cat([lidar, scal], dim=-1)}, batch_size=[n], device=self.device)

    def get_observations(self):
        return self._td(self._obs)

    def reset(self):
        self._obs, _ = self.venv.reset()
        self.episode_length_buf.zero_()
        return self._td(self._obs)

    def step(self, actions):
        t = self._torch
        a = actions.detach().cpu().numpy() if hasattr(actions, "detach") else np.asarray(actions)
        obs, rew, term, trunc, infos = self.venv.step(a)
        self._obs = obs
        done = term | trunc
        self.episode_length_buf += 1
        extras: dict[str, Any] = {"time_outs": t.as_tensor(trunc, device=self.device)}
        if done.any():
            idx = np.flatnonzero(done)
            fo = infos["final_obs"]
            final = {k: np.stack([fo[i][k] for i in idx]) for k in fo[idx[0]]}
            extras["final_observations"] = self._td(final)
            extras["final_mask"] = t.as_tensor(done, device=self.device)
            fi = infos["final_info"]
            log = {}
            for key in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction"):
                vals = np.asarray(fi[key], dtype=float)[idx]
                log[f"/loading/{key}"] = float(vals.mean())
            extras["log"] = log
            self.episode_length_buf[t.as_tensor(idx)] = 0
        return (self._td(obs), t.as_tensor(rew, dtype=t.float32, device=self.device),
                t.as_tensor(done, device=self.device), extras)

    def close(self):
        self.venv.close()


try:  # make isinstance(x, rsl_rl.env.VecEnv) true without inheriting its abstract __init__ contract
    from rsl_rl.env import VecEnv as _RslVecEnv
    _RslVecEnv.register(RslRlVecEnv)
except Exception:  # pragma: no cover - rsl-rl missing
    pass
