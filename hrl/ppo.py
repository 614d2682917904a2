"""rsl-rl's PPO (OnPolicyRunner) as an alternative trainer for the MA (kind "ppo", configs/train_ppo.yaml).

The runner wants an rsl-rl `VecEnv`: observations a TensorDict of named groups (2-D vectors, 4-D images),
resets done inside `step`, `extras["time_outs"]` for truncations. If `env.id` builds such a VecEnv (the
batched loader: `hrl.ppo:make_lhd_vec_env`, lhd_taichi's RslRlVecEnv), it is used as is; a Gymnasium env is wrapped in `GymVecEnv` (N
copies stepped in turn, every Dict key a group, uint8 images scaled to [0, 1], loading envs get a fresh
pile every `loadings_per_pile` loadings and a random target per loading).

`cfg.ppo` is the runner's own config dict (rsl-rl 5.5 keys: num_steps_per_env, save_interval, obs_groups,
algorithm, actor, critic); its extra key `vec_env: {num_envs, loadings_per_pile}` is taken out first.
Checkpoints are written atomically to OUT/checkpoints/last.pt (`--resume` continues from it) and the actor
to OUT/ppo_policy.pt (for `lhd eval --ma ppo:OUT`).
"""
from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch
from gymnasium import spaces
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from hrl import checkpoint as ckpt
from hrl.config import TrainConfig
from hrl.envs import make_env


def obs_to_groups(space: spaces.Space, obs, batched: bool) -> dict[str, torch.Tensor]:
    """Gymnasium observation -> {group: float tensor}; images (C,H,W) scaled to [0, 1] if uint8."""
    items = dict(space.spaces) if isinstance(space, spaces.Dict) else {"obs": space}
    get = (lambda k: obs[k]) if isinstance(space, spaces.Dict) else (lambda k: obs)
    out = {}
    for k, sp in items.items():
        x = torch.as_tensor(np.asarray(get(k)), dtype=torch.float32)
        if sp.dtype == np.uint8:
            x = x / 255.0
        if len(sp.shape) == 2:  # (H, W) -> (1, H, W)
            x = x.unsqueeze(-3)
        out[k] = x if batched else x.unsqueeze(0)
    return out


class GymVecEnv(VecEnv):
    def __init__(self, envs: list, loadings_per_pile: int = 20, seed: int = 0, device: str = "cpu"):
        self.envs, self.num_envs, self.device = envs, len(envs), device
        self.space = envs[0].observation_space
        self.num_actions = int(envs[0].action_space.shape[0])
        spec = getattr(envs[0], "spec", None)
        self.max_episode_length = int(getattr(spec, "max_episode_steps", None) or getattr(envs[0].unwrapped, "max_steps", 1000))
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long)
        self.cfg = {}
        self.loadings_per_pile = loadings_per_pile
        self.rng = np.random.default_rng(seed)
        self.episodes = np.zeros(self.num_envs, dtype=np.int64)
        self.is_loading = callable(getattr(envs[0].unwrapped, "reset_pile", None))
        self.obs = [self._reset(i) for i in range(self.num_envs)]

    def _reset(self, i: int):
        env = self.envs[i]
        if self.is_loading and self.episodes[i] % self.loadings_per_pile == 0:
            env.unwrapped.reset_pile(pile_shape=None, max_generation=0, seed=int(self.rng.integers(2**31)))
        obs, _ = env.reset(seed=int(self.rng.integers(2**31)))
        self.episode_length_buf[i] = 0
        return obs

    def _stack(self) -> TensorDict:
        groups = [obs_to_groups(self.space, o, batched=False) for o in self.obs]
        return TensorDict({k: torch.cat([g[k] for g in groups]) for k in groups[0]}, batch_size=[self.num_envs])

    def get_observations(self) -> TensorDict:
        return self._stack()

    def step(self, actions: torch.Tensor):
        acts = actions.detach().cpu().numpy()
        rew = torch.zeros(self.num_envs)
        dones = torch.zeros(self.num_envs, dtype=torch.long)
        time_outs = torch.zeros(self.num_envs)
        for i, env in enumerate(self.envs):
            low, high = env.action_space.low, env.action_space.high
            obs, r, term, trunc, _ = env.step(np.clip(acts[i], low, high).astype(np.float32))
            self.episode_length_buf[i] += 1
            rew[i] = float(r)
            if term or trunc:
                dones[i], time_outs[i] = 1, float(trunc and not term)
                self.episodes[i] += 1
                obs = self._reset(i)
            self.obs[i] = obs
        return self._stack(), rew, dones, {"time_outs": time_outs}


class AtomicOnPolicyRunner(OnPolicyRunner):
    """OnPolicyRunner whose saves are atomic and also refresh OUT/checkpoints/last.pt and OUT/ppo_policy.pt."""

    out_dir: Path
    policy_meta: dict

    def save(self, path: str, infos: dict | None = None) -> None:
        d = self.alg.save()
        d["iter"] = self.current_learning_iteration + 1  # iterations completed: resume starts at the next one
        d["infos"] = infos
        d["rng"] = ckpt.rng_state()
        ckpt.atomic_save(d, path)
        ckpt.atomic_save(d, self.out_dir / "checkpoints" / "last.pt")
        ckpt.atomic_save({"kind": "ppo_policy", "actor": self.alg.get_policy().state_dict(), **self.policy_meta},
                         self.out_dir / "ppo_policy.pt")


def make_lhd_vec_env(num_envs: int = 2, config: str = "env", overrides: dict | None = None, seed: int | None = None,
                     kind: str = "auto"):
    """The vector loader for rsl-rl: lhd_taichi.vector.RslRlVecEnv over `lhd_taichi.async_vector.make_vec_env`
    (kind "auto" = the fastest measured: one worker process per env; "batched": one world; imported lazily)."""
    from lhd_taichi.async_vector import make_vec_env
    from lhd_taichi.vector import RslRlVecEnv
    return RslRlVecEnv(make_vec_env(num_envs, config, overrides, seed=seed, kind=kind))


def _is_vec_env(env) -> bool:  # rsl-rl only duck-types its VecEnv
    return isinstance(env, VecEnv) or all(hasattr(env, k) for k in ("get_observations", "num_envs", "num_actions"))


def _single_space(env):
    sp = getattr(env, "space", None)
    if sp is None and hasattr(env, "venv"):
        sp = getattr(env.venv, "single_observation_space", None)
    return sp


def _build_vec_env(cfg: TrainConfig, vec_cfg: dict) -> VecEnv:
    env0 = make_env(cfg.env)
    if _is_vec_env(env0):
        return env0
    envs = [env0] + [make_env(cfg.env) for _ in range(int(vec_cfg.get("num_envs", 1)) - 1)]
    return GymVecEnv(envs, int(vec_cfg.get("loadings_per_pile", 20)), cfg.seed, cfg.device)


def train_ppo(cfg: TrainConfig, resume: bool = False) -> dict:
    import time
    torch.set_num_threads(max(1, cfg.torch_threads))
    ckpt.seed_everything(cfg.seed)
    run_cfg = copy.deepcopy(dict(cfg.ppo))
    vec_cfg = dict(run_cfg.pop("vec_env", {}) or {})
    for k in ("num_steps_per_env", "save_interval", "obs_groups", "algorithm", "actor", "critic"):
        if k not in run_cfg:
            raise ValueError(f"ppo config lacks '{k}' (rsl-rl 5.5 OnPolicyRunner keys, see configs/train_ppo.yaml)")
    env = _build_vec_env(cfg, vec_cfg)
    out = Path(cfg.out_dir)
    obs0 = env.get_observations()
    runner = AtomicOnPolicyRunner(env, copy.deepcopy(run_cfg), log_dir=str(out / "tb"), device=cfg.device)
    runner.out_dir = out
    runner.policy_meta = {"actor_cfg": copy.deepcopy(run_cfg["actor"]), "obs_groups": runner.cfg["obs_groups"],
                          "example_obs": {k: torch.zeros_like(v[:1]) for k, v in obs0.items()},
                          "num_actions": env.num_actions, "obs_space": _single_space(env)}
    last = out / "checkpoints" / "last.pt"
    if resume and last.exists():
        runner.load(str(last))
        state = ckpt.load(last)
        if "rng" in state:
            ckpt.set_rng_state(state["rng"])
    todo = cfg.ppo_iterations - runner.current_learning_iteration
    t0, c0 = time.perf_counter(), time.process_time()
    if todo > 0:
        runner.learn(todo)
    return {"iterations": runner.current_learning_iteration + (1 if todo > 0 else 0),
            "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}


def load_ppo_actor(path, device: str = "cpu"):
    """`ppo_policy.pt` -> (actor module, obs -> TensorDict function) for `lhd eval --ma ppo:...`."""
    from rsl_rl.utils import resolve_class
    d = ckpt.load(path)
    if d.get("kind") != "ppo_policy":
        raise ValueError(f"{path} is not a ppo_policy.pt file written by `lhd train` kind ppo")
    cls, actor_cfg = resolve_class(d["actor_cfg"])
    example = TensorDict(d["example_obs"], batch_size=[1])
    actor = cls(example, d["obs_groups"], "actor", d["num_actions"], **actor_cfg).to(device)
    actor.load_state_dict(d["actor"])
    actor.eval()
    space = d["obs_space"]
    if space is None:
        raise ValueError(f"{path} does not record the observation space; cannot rebuild the actor's inputs")
    needed = sorted(d["obs_groups"]["actor"])
    missing = [g for g in needed if g not in (space.spaces if isinstance(space, spaces.Dict) else {"obs": 0})]
    if missing:
        raise ValueError(f"{path}: the actor reads groups {missing} that are not keys of the env's observation; "
                         f"train PPO on the Dict keys themselves (see configs/train_ppo.yaml)")

    def to_obs(obs):
        return TensorDict(obs_to_groups(space, obs, batched=False), batch_size=[1]).to(device)
    return actor, to_obs
