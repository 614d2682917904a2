"""Controllers for `lhd eval`, resolved from spec strings (lazily: hrl never imports lhd_taichi at import time).

Two levels, each a tiny protocol:

    loading level (the MA's job)              position level (the MPA's job)
      reset(target_y: float) -> None            seed(seed: int) -> None            (optional)
      act(obs) -> action                        choose_position(pile_image) -> y [m]
      bind(env) -> self        (optional)       bind(env) -> self                  (optional)

`bind(env)` is called with the loading env after every `env.reset` (loading level) or pile reset
(position level), so scripted controllers can read privileged measurements (the ALC does).

Loading-level specs (`--ma`):
    sac:PATH          a SAC MA: PATH is `ma_policy.pt`, a run directory holding it, or a run checkpoint
    ppo:PATH          an rsl-rl PPO actor written by `lhd train` kind ppo (`ppo_policy.pt` or its run dir)
    alc[:CONFIG]      the admittance controller `lhd_taichi.alc.ALC(CONFIG)` (default configs/alc.yaml)
    py:MOD:FN[:ARG]   any factory `FN(ARG)` / `FN()` returning an object with reset/act (stand-ins)

Position-level specs (`--positions`):
    mpa:PATH | sac:PATH   a SAC MPA (`mpa_policy.pt`, a run dir or checkpoint), deterministic
    random                uniform in the target range (the paper's controllers B and C)
    fixed:Y               always Y metres (e.g. fixed:0.0, the drift centre)
    edge[:CONFIG]         the ALC's scripted choice: where the pile edge sticks out farthest
    py:MOD:FN[:ARG]       any factory returning an object with choose_position (and optionally seed)
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from hrl import checkpoint as ckpt
from hrl.envs import resolve_callable, to_target


def _policy_file(path: str, name: str) -> Path:
    p = Path(path)
    if p.is_dir():
        for cand in (p / f"{name}_policy.pt", p / "checkpoints" / "last.pt"):
            if cand.is_file():
                return cand
        raise FileNotFoundError(f"{p} holds neither {name}_policy.pt nor checkpoints/last.pt")
    if not p.is_file():
        raise FileNotFoundError(f"controller file not found: {p}")
    return p


def load_sac_agent(path: str, name: str, device: str = "cpu"):
    from hrl.options import _agent_state
    from hrl.sac import SAC
    f = _policy_file(path, name)
    state = _agent_state(ckpt.load(f), name, f)
    cfg = state["cfg"]
    cfg.sac.buffer_size = cfg.sac.batch_size  # acting needs no replay memory
    cfg.sac.prior_fraction = 0.0
    agent = SAC(state["obs_space"], state["action_space"], cfg, device)
    agent.load_state_dict(state, networks_only=True)
    return agent


def _sac_state(path: str, name: str):
    from hrl.options import _agent_state
    f = _policy_file(path, name)
    return _agent_state(ckpt.load(f), name, f)


class SacLoading:
    """A SAC MA, deterministic. One trained with a teacher (hrl/teacher.py) brings it along: the teacher is
    stepped on every observation, its features are added to the MA's, and a residual MA's action is
    clip(a_teacher + beta * pi(s)), exactly as in training."""

    def __init__(self, path: str, device: str = "cpu"):
        self.agent = load_sac_agent(path, "ma", device)
        t = _sac_state(path, "ma").get("teacher")
        self.teacher = None
        if t is not None:
            from hrl.teacher import Teacher
            self.teacher = Teacher.from_state(t, self.agent.action_space, device)

    def bind(self, env):
        if self.teacher is not None:
            self.teacher.bind(env)
        return self

    @property
    def observation_keys(self):
        """The env's observation keys this MA reads (None: all of them): not its teacher's `ma_obs_exclude`
        keys, unless the teacher itself reads them."""
        if self.teacher is None or not self.teacher.exclude:
            return None
        t_keys = getattr(self.teacher.ctl, "observation_keys", None)
        if t_keys is None:
            return None
        own = [k for k in getattr(self.agent.obs_space, "spaces", {}) if k not in self.teacher.extras]
        return tuple(sorted(set(own) | set(t_keys)))

    def reset(self, target_y: float) -> None:
        if self.teacher is not None:
            self.teacher.reset(target_y)

    def act(self, obs) -> np.ndarray:
        if self.teacher is None:
            return self.agent.act(self.agent.encode(obs), deterministic=True)
        self.teacher.observe(obs)
        a = self.agent.act(self.agent.encode(self.teacher.augment(obs)), deterministic=True)
        return self.teacher.compose(a)


class PpoLoading:
    def __init__(self, path: str, device: str = "cpu"):
        from hrl.ppo import load_ppo_actor
        self.actor, self.to_obs = load_ppo_actor(_policy_file(path, "ppo"), device)

    def reset(self, target_y: float) -> None:
        pass

    @torch.no_grad()
    def act(self, obs) -> np.ndarray:
        return self.actor(self.to_obs(obs))[0].cpu().numpy().astype(np.float32)


class SacPosition:
    reads_image = True  # choose_position looks at the pile image (the others do not: it is not rendered for them)

    def __init__(self, path: str, yrange, device: str = "cpu"):
        self.agent, self.yrange = load_sac_agent(path, "mpa", device), yrange

    def seed(self, seed: int) -> None:
        pass

    def choose_position(self, pile_image) -> float:
        a = self.agent.act(self.agent.encode(pile_image), deterministic=True)
        return to_target(float(a[0]), self.yrange)


class RandomPosition:
    reads_image = False

    def __init__(self, yrange):
        self.yrange, self.rng = yrange, np.random.default_rng(0)

    def seed(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def choose_position(self, pile_image) -> float:
        return float(self.rng.uniform(*self.yrange))


class FixedPosition:
    reads_image = False

    def __init__(self, y: float, yrange):
        lo, hi = yrange
        if not lo <= y <= hi:
            raise ValueError(f"fixed position {y} m is outside the target range [{lo}, {hi}] m")
        self.y = y

    def seed(self, seed: int) -> None:
        pass

    def choose_position(self, pile_image) -> float:
        return self.y


class EdgePosition:
    """The ALC's position rule (lhd_taichi.alc.ALC.choose_position, mode "edge"); needs the bound env."""
    reads_image = False  # it reads the env's heightmap itself

    def __init__(self, alc, yrange):
        self.alc, self.yrange, self.env = alc, yrange, None

    def bind(self, env):
        self.env = env
        return self

    def seed(self, seed: int) -> None:
        pass

    def choose_position(self, pile_image) -> float:
        if self.env is None:
            raise RuntimeError("EdgePosition needs bind(env) before choose_position")
        a = float(np.asarray(self.alc.choose_position(env=self.env)).reshape(-1)[0])
        return to_target(a, self.yrange)


def _alc_module(spec: str):
    try:
        from lhd_taichi import alc  # lazily: the simulator's package
    except ImportError as e:
        raise ValueError(f"'{spec}': the admittance controller (lhd_taichi.alc) is not available: {e}") from None
    if not hasattr(alc, "ALC"):
        raise ValueError(f"'{spec}': lhd_taichi.alc has no ALC class (see docs/hrl.md)")
    return alc


def _py(spec_rest: str):
    parts = spec_rest.split(":")
    if len(parts) < 2:
        raise ValueError(f"py:{spec_rest}: expected py:package.module:factory[:argument]")
    fn = resolve_callable(f"{parts[0]}:{parts[1]}")
    return fn(":".join(parts[2:])) if len(parts) > 2 else fn()


def load_loading_controller(spec: str, device: str = "cpu"):
    kind, _, rest = spec.partition(":")
    if kind == "sac":
        return SacLoading(rest, device)
    if kind == "ppo":
        return PpoLoading(rest, device)
    if kind == "alc":
        return _alc_module(spec).ALC(rest or None)
    if kind == "py":
        ctl = _py(rest)
        for m in ("reset", "act"):
            if not callable(getattr(ctl, m, None)):
                raise TypeError(f"'{spec}' built a {type(ctl).__name__} without {m}()")
        return ctl
    raise ValueError(f"unknown loading controller spec '{spec}' (sac:PATH, ppo:PATH, alc[:CONFIG], py:MOD:FN)")


def load_position_controller(spec: str, yrange, device: str = "cpu"):
    kind, _, rest = spec.partition(":")
    if kind in ("mpa", "sac"):
        return SacPosition(rest, yrange, device)
    if kind == "random":
        return RandomPosition(yrange)
    if kind == "fixed":
        try:
            y = float(rest)
        except ValueError:
            raise ValueError(f"'{spec}': fixed:Y needs a number of metres, got '{rest}'") from None
        return FixedPosition(y, yrange)
    if kind == "edge":
        return EdgePosition(_alc_module(spec).ALC(rest or None, position_mode="edge",
                                                  target_range=max(abs(yrange[0]), abs(yrange[1]))), yrange)
    if kind == "py":
        ctl = _py(rest)
        if not callable(getattr(ctl, "choose_position", None)):
            raise TypeError(f"'{spec}' built a {type(ctl).__name__} without choose_position()")
        return ctl
    raise ValueError(f"unknown position controller spec '{spec}' (mpa:PATH, random, fixed:Y, edge, py:MOD:FN)")
