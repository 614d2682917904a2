"""The MA's teacher: a scripted loading controller (the admittance controller, ALC) stepped alongside the learner.

Three uses, each named and switchable in the train config (docs/hrl.md section 2.2):

* **residual RL** (`residual_beta: b > 0`): the executed action is clip(a_teacher(s) + b * pi(s)); the policy's
  output is a correction, and with `net.zero_init_mean: true` its mean is exactly zero at the start, so the
  untrained MA drives exactly as the teacher does;
* **observation extras** (`ma_obs_extras: [...]`): named 1-D keys added to the MA's observation Dict:
  `alc_action` (the teacher's action at this state) and the teacher's own features (`ALC.FEATURES`:
  `alc_phase`, `alc_dig_time`, `alc_force`, `alc_ground_speed`). With none listed and no residual, the MA's
  observation is exactly the paper's (the env's own Dict, untouched);
* **observation exclusions** (`ma_obs_exclude: [...]`): env keys the MA does not see (e.g. `depth`: a residual
  on a controller that uses no image may need none, and the image encoders are most of an update's cost);
* **labels**: the teacher's action at every step, in the agent's action space (0 for a residual agent: the
  correction that reproduces the teacher), is the behaviour-cloning label of that step's transition.

The teacher is stepped once per control step, exactly as when it drives alone (`act` on every observation,
including the first after reset), so its internal state (phase, force filter) is the same.
"""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

ACTION_KEY = "alc_action"


def _controller_features(ctl) -> dict[str, int]:
    return dict(getattr(ctl, "FEATURES", {}) or {})


class Teacher:
    def __init__(self, spec: str, action_space: spaces.Box, beta: float = 0.0, extras=(), controller=None,
                 config: dict | None = None, device: str = "cpu", exclude=()):
        self.spec, self.beta, self.extras, self.exclude = spec, float(beta), list(extras), list(exclude)
        if controller is None:
            controller = _build(spec, config, device)
        self.ctl = controller
        self.low = np.asarray(action_space.low, np.float32)
        self.high = np.asarray(action_space.high, np.float32)
        self.act_dim = int(action_space.shape[0])
        known = {ACTION_KEY: self.act_dim, **_controller_features(self.ctl)}
        unknown = [k for k in self.extras if k not in known]
        if unknown:
            raise ValueError(f"ma_obs_extras {unknown} are not features of teacher '{spec}' (known: {sorted(known)})")
        self.sizes = {k: known[k] for k in self.extras}
        self.a = np.zeros(self.act_dim, np.float32)

    # ---- the loading-controller protocol -------------------------------------------------------------------
    def bind(self, env) -> "Teacher":
        if hasattr(self.ctl, "bind"):
            self.ctl.bind(env)
        return self

    def reset(self, target_y: float) -> None:
        self.ctl.reset(target_y)

    def observe(self, obs) -> np.ndarray:
        """Step the teacher on this observation: its action here (kept for compose/label/augment)."""
        self.a = np.asarray(self.ctl.act(obs), np.float32).reshape(-1)
        return self.a

    # ---- what the learner sees and does --------------------------------------------------------------------
    @property
    def residual(self) -> bool:
        return self.beta > 0

    def compose(self, action) -> np.ndarray:
        """The executed action: the teacher's plus beta times the policy's correction (residual), or the
        policy's own action."""
        a = np.asarray(action, np.float32).reshape(-1)
        if not self.residual:
            return a
        return np.clip(self.a + np.float32(self.beta) * a, self.low, self.high).astype(np.float32)

    def label(self) -> np.ndarray:
        """The teacher's action at the current state in the agent's action space."""
        return np.zeros(self.act_dim, np.float32) if self.residual else self.a.copy()

    def augment(self, obs):
        if not self.extras and not self.exclude:
            return obs
        if not isinstance(obs, dict):
            raise TypeError("ma_obs_extras and ma_obs_exclude need a Dict observation")
        out = {k: v for k, v in obs.items() if k not in self.exclude}
        feats = self.ctl.features() if any(k != ACTION_KEY for k in self.extras) else {}
        for k in self.extras:
            out[k] = self.a.copy() if k == ACTION_KEY else np.asarray(feats[k], np.float32).reshape(-1)
        return out

    def observation_space(self, base: spaces.Space) -> spaces.Space:
        if not self.extras and not self.exclude:
            return base
        if not isinstance(base, spaces.Dict):
            raise TypeError("ma_obs_extras and ma_obs_exclude need a Dict observation space")
        missing = [k for k in self.exclude if k not in base.spaces]
        if missing:
            raise ValueError(f"ma_obs_exclude {missing} are not keys of the env's observation "
                             f"(keys: {sorted(base.spaces)})")
        d = {k: v for k, v in base.spaces.items() if k not in self.exclude}
        if not d and not self.sizes:
            raise ValueError(f"ma_obs_exclude {self.exclude} leaves the MA no observation")
        for k, n in self.sizes.items():
            if k in d:
                raise ValueError(f"ma_obs_extras key '{k}' is already an observation key")
            d[k] = spaces.Box(-np.inf, np.inf, (n,), np.float32)
        return spaces.Dict(d)

    # ---- shipping it with a policy -------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        cfg = self.ctl.config_dict() if hasattr(self.ctl, "config_dict") else None
        return {"spec": self.spec, "config": cfg, "beta": self.beta, "extras": list(self.extras),
                "exclude": list(self.exclude)}

    @classmethod
    def from_state(cls, d: dict, action_space: spaces.Box, device: str = "cpu") -> "Teacher":
        return cls(d["spec"], action_space, d["beta"], d["extras"], config=d.get("config"), device=device,
                   exclude=d.get("exclude", ()))


def _build(spec: str, config: dict | None, device: str):
    from hrl.controllers import _alc_module, load_loading_controller
    if config is not None and spec.partition(":")[0] == "alc":  # the shipped parameters, not the file's today
        return _alc_module(spec).ALC(config)
    return load_loading_controller(spec, device)


class TeacherWrapper(gym.Wrapper):
    """The loading env as the learner sees it: extras in the observation, the residual composed into the action.
    The final step's info (and every step's) gains `teacher_label` (the label of the transition just taken) and
    `executed_action`."""

    def __init__(self, env: gym.Env, teacher: Teacher):
        super().__init__(env)
        self.teacher = teacher
        self.observation_space = teacher.observation_space(env.observation_space)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        t = self.teacher
        t.bind(self.env)
        ty = getattr(self.env.unwrapped, "target_y", None)
        if ty is None:
            ty = (kwargs.get("options") or {}).get("target_y")
        t.reset(ty)
        t.observe(obs)
        return t.augment(obs), info

    def step(self, action):
        t = self.teacher
        label = t.label()
        a = t.compose(action)
        obs, r, term, trunc, info = self.env.step(a)
        info = {**info, "teacher_label": label, "executed_action": a}
        t.observe(obs)
        return t.augment(obs), r, term, trunc, info
