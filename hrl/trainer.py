"""Training runs: the shared run machinery and the plain SAC trainer (kind "sac").

Every run owns `out_dir/`:

    checkpoints/last.pt     full state (networks, optimisers, buffers, counters, RNG states), written atomically
    <agent>_policy.pt       the acting part only (for `lhd eval` and stage 2/3 initialisation), atomically
    tb/                     TensorBoard scalars
    summary.json            counters, wall-clock and CPU time, recent returns (rewritten at each checkpoint)
    config.yaml             the resolved config of the run

Checkpoints are taken at episode (loading) boundaries only, so a resumed run continues exactly where the
saved one stood; a run killed at any moment loses at most the work since its last checkpoint.
"""
from __future__ import annotations

import json
import time
from collections import deque
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from hrl import checkpoint as ckpt
from hrl.config import TrainConfig
from hrl.envs import make_env
from hrl.sac import SAC


class Run:
    """Counters, time accounting, logging and checkpoint files common to all trainers."""

    agents: dict[str, SAC]

    def __init__(self, cfg: TrainConfig):
        self.cfg = cfg
        self.out = Path(cfg.out_dir)
        self.ckpt_path = self.out / "checkpoints" / "last.pt"
        torch.set_num_threads(max(1, cfg.torch_threads))
        ckpt.seed_everything(cfg.seed)
        self.counters = {"steps": 0, "episodes": 0, "loadings": 0, "wall_s": 0.0, "cpu_s": 0.0, "last_ckpt": 0}
        self.returns: deque = deque(maxlen=100)
        self.writer = None
        self._t0 = self._c0 = None

    # ---- time accounting ----------------------------------------------------------------------------------
    def _clock_start(self):
        self._t0, self._c0 = time.perf_counter(), time.process_time()

    def _clock_take(self):
        if self._t0 is None:
            self._clock_start()
            return
        t, c = time.perf_counter(), time.process_time()
        self.counters["wall_s"] += t - self._t0
        self.counters["cpu_s"] += c - self._c0
        self._t0, self._c0 = t, c

    def elapsed(self) -> tuple[float, float]:
        """(wall-clock s, CPU s) of this run so far, summed over resumes. The CPU time is this process's plus its
        Ray rollout workers' (counter `ray_worker_cpu_s`: each returned loading's CPU time in its worker)."""
        workers = self.counters.get("ray_worker_cpu_s", 0.0)
        if self._t0 is None:
            return self.counters["wall_s"], self.counters["cpu_s"] + workers
        return (self.counters["wall_s"] + time.perf_counter() - self._t0,
                self.counters["cpu_s"] + workers + time.process_time() - self._c0)

    def cpu_budget_spent(self) -> bool:
        """max_cpu_hours reached (the process's CPU time and its Ray workers', summed over resumes)."""
        return bool(self.cfg.max_cpu_hours) and self.elapsed()[1] >= 3600 * self.cfg.max_cpu_hours

    # ---- logging ------------------------------------------------------------------------------------------
    def open_writer(self):
        from torch.utils.tensorboard import SummaryWriter
        self.out.mkdir(parents=True, exist_ok=True)
        self.writer = SummaryWriter(str(self.out / "tb"), purge_step=self.counters["steps"] or None)
        cfg_file = self.out / "config.yaml"
        cfg_file.write_text(OmegaConf.to_yaml(OmegaConf.structured(self.cfg)))

    def log(self, scalars: dict, step: int):
        if self.writer is not None:
            for k, v in scalars.items():
                self.writer.add_scalar(k, v, step)

    # ---- checkpoints --------------------------------------------------------------------------------------
    def extra_state(self) -> dict:
        return {}

    def load_extra_state(self, d: dict) -> None:
        pass

    def save(self) -> Path:
        self._clock_take()
        state = {"kind": self.cfg.kind, "counters": dict(self.counters), "returns": list(self.returns),
                 "agents": {k: a.state_dict() for k, a in self.agents.items()},
                 "rng": ckpt.rng_state(), "extra": self.extra_state(), "config": asdict(self.cfg)}
        state["counters"]["last_ckpt"] = self.counters["steps"]
        ckpt.atomic_save(state, self.ckpt_path)
        self.counters["last_ckpt"] = self.counters["steps"]
        for name, a in self.agents.items():
            ckpt.atomic_save({"kind": "sac_policy", "agent": name, **a.policy_state()}, self.out / f"{name}_policy.pt")
        self.write_summary()
        if self.writer is not None:
            self.writer.flush()
        return self.ckpt_path

    def restore(self, path: Path | None = None) -> bool:
        path = Path(path or self.ckpt_path)
        if not path.exists():
            return False
        state = ckpt.load(path)
        if state.get("kind") != self.cfg.kind:
            raise ValueError(f"{path} is a '{state.get('kind')}' checkpoint, this run is '{self.cfg.kind}'")
        missing = set(self.agents) - set(state["agents"])
        if missing:
            raise ValueError(f"{path} lacks agents {sorted(missing)}")
        for k, a in self.agents.items():
            try:
                a.load_state_dict(state["agents"][k])
            except (RuntimeError, ValueError, KeyError) as e:  # e.g. network sizes changed in the config
                raise ValueError(f"{path}: agent '{k}' does not fit this run's config: {e}") from None
        self.counters.update(state["counters"])
        self.returns = deque(state["returns"], maxlen=100)
        ckpt.set_rng_state(state["rng"])
        self.load_extra_state(state["extra"])
        return True

    def write_summary(self, extra: dict | None = None):
        c = self.counters
        d = {**c, "cpu_hours": (c["cpu_s"] + c.get("ray_worker_cpu_s", 0.0)) / 3600.0, "recent_returns": list(self.returns)[-20:],
             "mean_return_last5": float(np.mean(list(self.returns)[-5:])) if self.returns else None}
        if extra:
            d.update(extra)
        self.out.mkdir(parents=True, exist_ok=True)
        tmp = self.out / "summary.json.tmp"
        tmp.write_text(json.dumps(d, indent=1))
        tmp.replace(self.out / "summary.json")

    def progress_bar(self, total: int, initial: int, unit: str):
        if not self.cfg.progress:
            return None
        from tqdm import tqdm
        return tqdm(total=total or None, initial=initial, unit=unit, dynamic_ncols=True, leave=False)


class SACTrainer(Run):
    """SAC on any Gymnasium env (Box or Dict of Box observations, Box actions), one env, episodes to the end."""

    def __init__(self, cfg: TrainConfig):
        super().__init__(cfg)
        self.env = make_env(cfg.env)
        self.agent = SAC(self.env.observation_space, self.env.action_space, cfg.ma, cfg.device, seed=cfg.seed)
        self.agents = {"ma": self.agent}

    def episode_seed(self) -> int:
        return (self.cfg.seed * 1_000_003 + self.counters["episodes"]) % 2**31

    def run_episode(self, bar=None) -> float:
        agent, c = self.agent, self.counters
        obs, _ = self.env.reset(seed=self.episode_seed())
        codes = agent.encode(obs)
        agent.observe(codes)
        ret, done, info = 0.0, False, {}
        while not done:
            a = agent.act(codes) if agent.ready() else agent.random_action()
            obs, r, term, trunc, info = self.env.step(a)
            nxt = agent.encode(obs)
            agent.observe(nxt)
            agent.buffer.add(codes, a, r, nxt, term)
            c["steps"] += 1
            ret += float(r)
            if agent.ready():
                for _ in range(agent.sac.updates_per_step):
                    info = agent.update()
                if c["steps"] % self.cfg.log_every == 0:
                    self.log(info, c["steps"])
            codes, done = nxt, bool(term or trunc)
            if bar is not None:
                bar.update(1)
        c["episodes"] += 1
        self.returns.append(ret)
        wall, cpu = self.elapsed()
        self.log({"episode/return": ret, "time/wall_h": wall / 3600, "time/cpu_h": cpu / 3600}, c["steps"])
        return ret

    def train(self, resume: bool = False) -> dict:
        if resume:
            self.restore()
        self.open_writer()
        self._clock_start()
        total = self.cfg.total_steps
        if total <= 0:
            raise ValueError("kind 'sac' needs total_steps > 0")
        bar = self.progress_bar(total, self.counters["steps"], "step")
        try:
            while self.counters["steps"] < total and not self.cpu_budget_spent():
                self.run_episode(bar)
                if self.counters["steps"] - self.counters["last_ckpt"] >= self.cfg.checkpoint_every:
                    self.save()
                if bar is not None and self.returns:
                    bar.set_postfix(ret=f"{self.returns[-1]:.1f}")
            self.save()
        finally:
            if bar is not None:
                bar.close()
            if self.writer is not None:
                self.writer.close()
        return dict(self.counters, mean_return_last5=float(np.mean(list(self.returns)[-5:])))
