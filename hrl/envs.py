"""Building environments from a config entry, and the loading-environment contract (docs/hrl.md).

`make_env(EnvSpec)`: `id` is either a Gymnasium id ("Pendulum-v1", "lhd/Mucking-v0"; a namespaced id
imports its package first so that its registration runs) or a "package.module:callable" factory called
with `kwargs`.

The loading env (`MuckingEnv`) is a plain Gymnasium env plus three members of its unwrapped object:

    env.unwrapped.reset_pile(pile_shape=None, max_generation=0, density=None, seed=None) -> None
    env.unwrapped.position_observation() -> np.ndarray          # the MPA's fixed depth image, 84 x 44
    env.unwrapped.target_y_range -> (y_min, y_max)              # m, optional (else the config's)

and `reset(seed=..., options={"target_y": y})` starting one loading on the current pile. The helpers below
are the only places hrl touches these, so the contract lives in one file.
"""
from __future__ import annotations

import importlib

import gymnasium as gym
import numpy as np

from hrl.config import EnvSpec

END_OF_LOADING_KEYS = ("mass", "duration", "energy", "position_error", "failure", "fill_fraction", "flatness")
PILE_SHAPES = ("convex", "concave", "left_skewed", "right_skewed")


def resolve_callable(target: str):
    if ":" not in target:
        raise ValueError(f"'{target}' is not of the form 'package.module:callable'")
    mod_name, fn_name = target.split(":", 1)
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise ValueError(f"cannot import module '{mod_name}' for '{target}': {e}") from None
    obj = mod
    for part in fn_name.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"module '{mod_name}' has no attribute '{fn_name}'")
        obj = getattr(obj, part)
    return obj


def make_env(spec: EnvSpec) -> gym.Env:
    kwargs = dict(spec.kwargs)
    if ":" in spec.id and "/" not in spec.id.split(":")[0]:
        env = resolve_callable(spec.id)(**kwargs)
        if spec.max_episode_steps and isinstance(env, gym.Env):
            env = gym.wrappers.TimeLimit(env, spec.max_episode_steps)
        return env
    if "/" in spec.id:  # a namespaced id: import the package that registers it (no plugin discovery)
        ns = spec.id.split("/")[0]
        for mod in ({"lhd": "lhd_taichi"}.get(ns, ns),):
            try:
                importlib.import_module(mod)
            except ImportError:
                pass
    try:
        return gym.make(spec.id, max_episode_steps=spec.max_episode_steps, **kwargs)
    except gym.error.Error as e:
        raise ValueError(f"cannot make environment '{spec.id}': {e}") from None


def observe_only(env: gym.Env, keys) -> bool:
    """Let the env render only these observation keys if it can skip the others (lhd's `MuckingEnv.observe_only`:
    the parts nobody reads become zeros). Returns whether it could."""
    fn = getattr(env.unwrapped, "observe_only", None)
    if callable(fn):
        fn(keys)
        return True
    return False


def check_loading_env(env: gym.Env) -> None:
    u = env.unwrapped
    missing = [m for m in ("reset_pile", "position_observation") if not callable(getattr(u, m, None))]
    if missing:
        raise TypeError(f"{type(u).__name__} is not a loading environment: it lacks {missing} (see docs/hrl.md)")


def target_range(env: gym.Env, fallback) -> tuple[float, float]:
    r = getattr(env.unwrapped, "target_y_range", None)
    lo, hi = (r if r is not None else fallback)
    return float(lo), float(hi)


def to_target(a: float, rng: tuple[float, float]) -> float:
    """Normalised position action in [-1, 1] -> lateral target y [m]."""
    lo, hi = rng
    return float(lo + (np.clip(a, -1.0, 1.0) + 1.0) * 0.5 * (hi - lo))


def from_target(y: float, rng: tuple[float, float]) -> float:
    lo, hi = rng
    return float(np.clip(2.0 * (y - lo) / (hi - lo) - 1.0, -1.0, 1.0))


def position_space(env: gym.Env) -> gym.spaces.Box:
    """The MPA's observation space: the env's `position_observation_space` if it has one, else inferred."""
    sp = getattr(env.unwrapped, "position_observation_space", None)
    if sp is not None:
        return sp
    img = np.asarray(env.unwrapped.position_observation())
    if img.dtype == np.uint8:
        return gym.spaces.Box(0, 255, img.shape, np.uint8)
    raise TypeError("a float position_observation needs env.unwrapped.position_observation_space with finite "
                    "bounds (for uint8 storage)")


def loading_record(info: dict, terminated: bool, truncated: bool) -> dict:
    """The end-of-loading fields of the final step's info (missing ones raise, naming the key)."""
    missing = [k for k in END_OF_LOADING_KEYS if k not in info]
    if missing:
        raise KeyError(f"end-of-loading info lacks {missing} (contract: docs/hrl.md)")
    rec = {k: float(info[k]) for k in END_OF_LOADING_KEYS if k != "failure"}
    rec["failure"] = bool(info["failure"])
    rec["terminated"], rec["truncated"] = bool(terminated), bool(truncated)
    # optional: the env's simulator failed (lhd_taichi: the soil solver's NaN/escape guard), not the controller
    err = info.get("soil_error") or info.get("sim_error")
    rec["sim_error"] = bool(err)
    if err:
        rec["sim_error_message"] = str(err)[:400]
    if info.get("failure_reason"):  # optional: why a controller's loading failed (lhd_taichi: left the soil grid)
        rec["failure_reason"] = str(info["failure_reason"])[:400]
    if "generation" in info:  # optional: how many sequences the pile has been dug by already (lhd_taichi's pool)
        rec["pile_generation"] = int(info["generation"])
    return rec
