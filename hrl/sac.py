"""Soft Actor-Critic (Haarnoja et al. 2018, with automatic entropy tuning), CleanRL-style.

One `SAC` object is one agent (the MA or the MPA): actor, N critics (twin by default) with Polyak-averaged
target copies, a learned temperature alpha, its replay buffer (and an optional prior buffer for RLPD-style
mixed batches), and an optional running normaliser of the vector observations.

    target  = r + gamma * (1 - terminated) * (min_i Q'_i(s', a') - alpha * log pi(a'|s')),  a' ~ pi(.|s')
    L_Q     = sum_i mean (Q_i(s, a) - target)^2
    L_pi    = mean (alpha * log pi(a~|s) - min_i Q_i(s, a~)),   a~ ~ pi(.|s)   (every policy_frequency updates)
    L_alpha = mean (-log alpha * (log pi(a~|s) + target_entropy))

With several updates per step the critics can carry dropout and LayerNorm (DroQ, Hiraoka et al. 2022).
"""
from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from gymnasium import spaces
from rsl_rl.modules import EmpiricalNormalization

from hrl.buffer import ReplayBuffer, concat_batches
from hrl.config import AgentConfig
from hrl.networks import Actor, QNetwork
from hrl.spaces import ObsCodec, batch1



def _adam(params, lr: float) -> torch.optim.Adam:
    """Adam with torch's fused kernel (one kernel for all parameters instead of a Python loop over them; on
    the CPU since torch 2.4): the per-parameter loop was 13 % of an update of the small SAC networks."""
    return torch.optim.Adam(params, lr=lr, fused=True)

class SAC:
    def __init__(self, obs_space: spaces.Space, action_space: spaces.Box, cfg: AgentConfig,
                 device: str = "cpu", seed: int = 0, n_critics: int | None = None):
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise TypeError(f"SAC needs a 1-D Box action space, got {action_space}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError("SAC needs finite action bounds")
        self.cfg, self.sac, self.device = cfg, cfg.sac, torch.device(device)
        self.obs_space, self.action_space = obs_space, action_space
        self.codec = ObsCodec(obs_space)
        self.act_dim = int(action_space.shape[0])
        self.low = action_space.low.astype(np.float32)
        self.high = action_space.high.astype(np.float32)
        torch.manual_seed(seed)  # network initialisation
        s, net = self.sac, cfg.net
        self.actor = Actor(self.codec, net, self.low, self.high, s.sigma_min).to(self.device)
        n_critics = s.n_critics if n_critics is None else n_critics
        self.critics = torch.nn.ModuleList(
            [QNetwork(self.codec, net, self.act_dim, s.critic_layernorm, s.critic_dropout) for _ in range(n_critics)]
        ).to(self.device)
        self.critic_targets = copy.deepcopy(self.critics)
        self.critic_targets.requires_grad_(False)
        self.actor_opt = _adam(self.actor.parameters(), s.actor_lr)
        self.critic_opt = _adam(self.critics.parameters(), s.critic_lr)
        self.target_entropy = float(-self.act_dim if s.target_entropy is None else s.target_entropy)
        self.log_alpha = torch.tensor(np.log(s.init_alpha), dtype=torch.float32, device=self.device, requires_grad=True)
        self.alpha_opt = _adam([self.log_alpha], s.alpha_lr)
        self.normalizer = (EmpiricalNormalization(self.codec.vector_dim).to(self.device)
                           if net.normalize_vector and self.codec.vector_dim else None)
        self.buffer = ReplayBuffer(self.codec, self.act_dim, s.buffer_size, seed=seed + 1)
        self.prior = (ReplayBuffer(self.codec, self.act_dim, s.prior_buffer_size, seed=seed + 2, labelled=True)
                      if s.prior_fraction > 0 else None)
        self.rng = np.random.default_rng(seed + 3)  # random actions before learning starts
        self.n_updates = 0
        self.normalizer_frozen = False  # set after pre-training: the inputs the clone was fitted on stay put
        self.policy_extras: dict = {}   # shipped with the policy (e.g. the teacher of a residual MA)

    # ---- acting -------------------------------------------------------------------------------------------
    @property
    def alpha(self) -> float:
        return float(self.log_alpha.exp())

    def _inputs(self, codes: dict) -> dict:
        x = self.codec.to_torch(codes, self.device)
        if self.normalizer is not None:
            x["vec"] = self.normalizer(x["vec"])
        return x

    def encode(self, obs) -> dict:
        return self.codec.encode(obs)

    def observe(self, codes: dict) -> None:
        """Update the running vector normaliser with one collected observation (training only)."""
        if self.normalizer is not None and not self.normalizer_frozen:
            self.normalizer.update(torch.as_tensor(codes["vec"][None], device=self.device))

    def freeze_normalizer(self) -> None:
        self.normalizer_frozen = True

    def reset_actor_optimizer(self, lr: float | None = None) -> None:
        """A fresh Adam for the actor (no moments carried over from behaviour cloning), at `lr` if given."""
        self.actor_opt = _adam(self.actor.parameters(), self.sac.actor_lr if lr is None else float(lr))

    @torch.no_grad()
    def q_values(self, codes_list: list[dict], actions: np.ndarray, chunk: int = 256) -> np.ndarray:
        """min_i Q_i(s, a) for a list of observations' codes and their actions (a diagnostic: against the
        Monte-Carlo returns of a finished loading, hrl.options)."""
        out = []
        for i in range(0, len(codes_list), chunk):
            part = codes_list[i:i + chunk]
            batch = {k: np.stack([c[k] for c in part]) for k in part[0]}
            obs = self._inputs(batch)
            a = torch.as_tensor(np.asarray(actions[i:i + chunk], np.float32), device=self.device)
            self.critics.eval()
            q = torch.cat([c(obs, a) for c in self.critics], dim=1).min(dim=1)[0]
            self.critics.train()
            out.append(q.cpu().numpy())
        return np.concatenate(out) if out else np.zeros(0, np.float32)

    @torch.no_grad()
    def sigma(self, codes: dict) -> np.ndarray:
        """The policy's sigma (before the tanh) at one observation (a diagnostic)."""
        _, log_std = self.actor(self._inputs(batch1(codes)))
        return log_std.exp()[0].cpu().numpy()

    @torch.no_grad()
    def act(self, codes: dict, deterministic: bool = False) -> np.ndarray:
        """One observation's codes -> action (numpy, inside the action bounds)."""
        self.actor.eval()
        a, _, mean = self.actor.sample(self._inputs(batch1(codes)))
        self.actor.train()
        return (mean if deterministic else a)[0].cpu().numpy().astype(np.float32)

    def random_action(self) -> np.ndarray:
        return self.rng.uniform(self.low, self.high).astype(np.float32)

    def ready(self) -> bool:
        return len(self.buffer) >= max(self.sac.learning_starts, 1)

    # ---- learning -----------------------------------------------------------------------------------------
    def sample_batch(self) -> dict:
        s = self.sac
        if self.prior is not None and len(self.prior) > 0:
            n_prior = int(round(s.batch_size * s.prior_fraction))
            b = concat_batches(self.buffer.sample(s.batch_size - n_prior), self.prior.sample(n_prior))
            b["n_prior"] = n_prior  # the prior rows are the batch's last n_prior
            return b
        return self.buffer.sample(s.batch_size)

    def pretrain_update(self) -> dict[str, float]:
        """One offline update on the prior buffer alone: critics by the TD target, actor by behaviour cloning."""
        b = self.prior.sample(self.sac.batch_size)
        b["n_prior"] = self.sac.batch_size
        return self.update(b, bc_only=True)

    def set_alpha(self, alpha: float) -> None:
        with torch.no_grad():
            self.log_alpha.fill_(float(np.log(alpha)))

    def bc_loss(self, actions: torch.Tensor, labels: torch.Tensor, has_label: torch.Tensor) -> torch.Tensor:
        """TD3+BC's behaviour-cloning term: squared error of the actor's action against the expert's label, in
        normalised action units, on every row of the batch that has a label (all prior rows, DAgger rows of
        either actor, and online rows when the expert is stepped alongside)."""
        err = ((actions - labels) / self.actor.action_scale).pow(2).sum(-1, keepdim=True)
        return (err * has_label).sum() / has_label.sum().clamp_min(1.0)

    def update(self, batch: dict | None = None, bc_only: bool = False, update_actor: bool = True) -> dict[str, float]:
        s = self.sac
        b = self.sample_batch() if batch is None else batch
        obs, next_obs = self._inputs(b["obs"]), self._inputs(b["next_obs"])
        actions = torch.as_tensor(b["actions"], device=self.device)
        rewards = torch.as_tensor(b["rewards"], device=self.device) * s.reward_scale
        terminated = torch.as_tensor(b["terminated"], device=self.device)
        labels = torch.as_tensor(b["labels"], device=self.device)
        has_label = torch.as_tensor(b["has_label"], device=self.device)
        alpha = self.log_alpha.exp().detach()
        # offline pre-training fits the critics to the expert's values without the soft (entropy) term: with a
        # near-deterministic clone alpha * log pi would dwarf the task reward (docs/results.md)
        alpha_target = torch.zeros_like(alpha) if bc_only else alpha

        with torch.no_grad():
            next_a, next_logp, _ = self.actor.sample(next_obs)
            targets = self.critic_targets
            if s.critic_subset and s.critic_subset < len(targets):  # RLPD/REDQ: a random subset's minimum
                idx = self.rng.choice(len(targets), size=s.critic_subset, replace=False)
                targets = [targets[int(i)] for i in idx]
            q_next = torch.min(torch.cat([q(next_obs, next_a) for q in targets], dim=1), dim=1, keepdim=True)[0]
            target = rewards + s.gamma * (1.0 - terminated) * (q_next - alpha_target * next_logp)
        qs = [q(obs, actions) for q in self.critics]
        critic_loss = sum(F.mse_loss(q, target) for q in qs)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        if s.grad_clip:
            torch.nn.utils.clip_grad_norm_(self.critics.parameters(), s.grad_clip)
        self.critic_opt.step()
        self.n_updates += 1
        info = {"loss/critic": critic_loss.item(), "q/mean": qs[0].mean().item(), "alpha": float(alpha)}

        if update_actor and self.n_updates % s.policy_frequency == 0:
            a, logp, det = self.actor.sample(obs)
            if bc_only:
                # offline pre-training: both the mean action and a sampled (reparameterised) action imitate the
                # prior controller, so sigma shrinks to what the clone can afford; the online phase's entropy
                # tuning opens it again. (An entropy bonus here instead drove sigma to the squashed Gaussian's
                # widest, near-uniform spread, and the first online loadings failed on that noise.)
                bc = self.bc_loss(det, labels, has_label)
                bc_sampled = self.bc_loss(a, labels, has_label)
                actor_loss = bc + bc_sampled
                info["loss/bc"] = bc.item()
                info["loss/bc_sampled"] = bc_sampled.item()
            else:
                # the critics' own weights get no gradient from the actor's loss (SpinningUp's freeze): the
                # backward pass skips their weight-gradient products, about a tenth of an update's matmuls; the
                # actor's gradient is the same
                self.critics.requires_grad_(False)
                try:
                    q_all = torch.cat([q(obs, a) for q in self.critics], dim=1)
                finally:
                    self.critics.requires_grad_(True)
                q_pi = q_all.mean(dim=1, keepdim=True) if s.actor_q == "mean" else q_all.min(dim=1, keepdim=True)[0]
                actor_loss = (alpha * logp - q_pi).mean()
                if s.bc_weight > 0 and float(has_label.sum()) > 0:  # TD3+BC's scale-free mix of SAC and BC
                    bc = self.bc_loss(det, labels, has_label)
                    actor_loss = actor_loss / q_pi.abs().mean().detach().clamp_min(1e-3) + s.bc_weight * bc
                    info["loss/bc"] = bc.item()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            if s.grad_clip:
                torch.nn.utils.clip_grad_norm_(self.actor.parameters(), s.grad_clip)
            self.actor_opt.step()
            info["loss/actor"] = actor_loss.item()
            info["entropy"] = -logp.mean().item()
            if self.n_updates % 100 == 0:
                with torch.no_grad():
                        info["sigma/min"] = float(self.actor(obs)[1].exp().min())
            if s.autotune and not bc_only:
                alpha_loss = (-self.log_alpha.exp() * (logp.detach() + self.target_entropy)).mean()
                self.alpha_opt.zero_grad()
                alpha_loss.backward()
                self.alpha_opt.step()
                info["loss/alpha"] = alpha_loss.item()

        if self.n_updates % s.target_frequency == 0:
            with torch.no_grad():
                for p, tp in zip(self.critics.parameters(), self.critic_targets.parameters()):
                    tp.mul_(1.0 - s.tau).add_(p, alpha=s.tau)
        return info

    # ---- checkpointing ------------------------------------------------------------------------------------
    def policy_state(self) -> dict:
        """What acting needs (the light `*_policy.pt` files): actor, normaliser, spaces, net config."""
        return {"actor": self.actor.state_dict(),
                "normalizer": None if self.normalizer is None else self.normalizer.state_dict(),
                "obs_space": self.obs_space, "action_space": self.action_space, "cfg": self.cfg,
                **self.policy_extras}

    def state_dict(self, with_buffer: bool = True) -> dict:
        d = {"actor": self.actor.state_dict(), "critics": self.critics.state_dict(),
             "critic_targets": self.critic_targets.state_dict(), "actor_opt": self.actor_opt.state_dict(),
             "critic_opt": self.critic_opt.state_dict(), "log_alpha": self.log_alpha.detach().clone(),
             "alpha_opt": self.alpha_opt.state_dict(),
             "normalizer": None if self.normalizer is None else self.normalizer.state_dict(),
             "n_updates": self.n_updates, "rng": self.rng.bit_generator.state,
             "normalizer_frozen": self.normalizer_frozen, **self.policy_extras,
             "obs_space": self.obs_space, "action_space": self.action_space, "cfg": self.cfg}
        if with_buffer:
            d["buffer"] = self.buffer.state_dict()
            d["prior"] = None if self.prior is None else self.prior.state_dict()
        return d

    def load_state_dict(self, d: dict, networks_only: bool = False) -> None:
        self.actor.load_state_dict(d["actor"])
        if self.normalizer is not None and d.get("normalizer") is not None:
            self.normalizer.load_state_dict(d["normalizer"])
        if "critics" not in d:  # a policy file: the actor only
            if not networks_only:
                raise ValueError("this file holds a policy only (no critics, optimisers or buffer); "
                                 "resume needs a full checkpoint")
            return
        self.critics.load_state_dict(d["critics"])
        self.critic_targets.load_state_dict(d["critic_targets"])
        if networks_only:
            return
        self.actor_opt.load_state_dict(d["actor_opt"])
        self.critic_opt.load_state_dict(d["critic_opt"])
        with torch.no_grad():
            self.log_alpha.copy_(d["log_alpha"])
        self.alpha_opt.load_state_dict(d["alpha_opt"])
        self.n_updates = d["n_updates"]
        self.rng.bit_generator.state = d["rng"]
        self.normalizer_frozen = bool(d.get("normalizer_frozen", False))
        if "buffer" in d:
            self.buffer.load_state_dict(d["buffer"])
        # a light checkpoint (hrl.export) may keep a small prior (demonstration) buffer without the online one
        if self.prior is not None and d.get("prior") is not None:
            self.prior.load_state_dict(d["prior"])
