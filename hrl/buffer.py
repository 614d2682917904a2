"""Replay buffer: a ring of (obs, action, reward, next_obs, terminated, label) with images stored as uint8.

`label` is the expert's action at that state (behaviour cloning's target), kept whoever acted: a prior
(demonstration) buffer is `labelled` (a row without an explicit label is labelled by its own action); in
an unlabelled buffer only rows added with a label carry one (`has_label`).

`next_obs` is stored explicitly for every transition, so the true final observation of a truncated
episode (time limit, the pile replaced after N loadings) is kept and bootstrapped from; `terminated`
(the task's own end: the end state, a failure) is the only flag that stops bootstrapping.
Sampling uses the buffer's own seeded numpy Generator, whose state is part of `state_dict()`.
"""
from __future__ import annotations

import numpy as np

from hrl.spaces import ObsCodec


class ReplayBuffer:
    def __init__(self, codec: ObsCodec, act_dim: int, capacity: int, seed: int = 0, labelled: bool = False):
        self.codec, self.act_dim, self.capacity = codec, act_dim, int(capacity)
        self.labelled = bool(labelled)
        self.obs = {k: np.zeros((self.capacity, *shape), dtype=dt) for k, (shape, dt) in codec.storage_specs().items()}
        self.next_obs = {k: np.zeros(v.shape, v.dtype) for k, v in self.obs.items()}  # lazily paged, like obs
        self.actions = np.zeros((self.capacity, act_dim), dtype=np.float32)
        self.rewards = np.zeros((self.capacity, 1), dtype=np.float32)
        self.terminated = np.zeros((self.capacity, 1), dtype=np.float32)
        self.labels = np.zeros((self.capacity, act_dim), dtype=np.float32)
        self.has_label = np.zeros((self.capacity, 1), dtype=np.float32)
        self.ptr = 0        # next slot to write
        self.size = 0       # filled slots
        self.added = 0      # transitions ever added
        self.rng = np.random.default_rng(seed)

    def __len__(self) -> int:
        return self.size

    def add(self, obs_codes: dict, action, reward: float, next_obs_codes: dict, terminated: bool, label=None) -> None:
        i = self.ptr
        for k in self.obs:
            self.obs[k][i] = obs_codes[k]
            self.next_obs[k][i] = next_obs_codes[k]
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape[0] != self.act_dim:
            raise ValueError(f"action has {a.shape[0]} values, the buffer expects {self.act_dim}")
        self.actions[i] = a
        self.rewards[i, 0] = float(reward)
        self.terminated[i, 0] = float(terminated)
        if label is None and self.labelled:
            label = a
        if label is not None:
            lab = np.asarray(label, dtype=np.float32).reshape(-1)
            if lab.shape[0] != self.act_dim:
                raise ValueError(f"label has {lab.shape[0]} values, the buffer expects {self.act_dim}")
            self.labels[i], self.has_label[i, 0] = lab, 1.0
        else:
            self.labels[i], self.has_label[i, 0] = 0.0, 0.0
        self.ptr = (self.ptr + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.added += 1

    def sample(self, batch_size: int) -> dict:
        if self.size == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        idx = self.rng.integers(0, self.size, size=batch_size)
        return {"obs": {k: v[idx] for k, v in self.obs.items()},
                "next_obs": {k: v[idx] for k, v in self.next_obs.items()},
                "actions": self.actions[idx], "rewards": self.rewards[idx], "terminated": self.terminated[idx],
                "labels": self.labels[idx], "has_label": self.has_label[idx]}

    # ---- checkpointing ------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        """The filled part of the buffer as *views* (no copy of a GB-sized buffer): serialise it at once."""
        n = self.size
        return {"capacity": self.capacity, "act_dim": self.act_dim, "ptr": self.ptr, "size": n, "added": self.added,
                "obs": {k: v[:n] for k, v in self.obs.items()},
                "next_obs": {k: v[:n] for k, v in self.next_obs.items()},
                "actions": self.actions[:n], "rewards": self.rewards[:n],
                "terminated": self.terminated[:n], "labels": self.labels[:n], "has_label": self.has_label[:n],
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, d: dict) -> None:
        if d["capacity"] != self.capacity or d["act_dim"] != self.act_dim:
            raise ValueError(f"buffer checkpoint has capacity {d['capacity']} / act_dim {d['act_dim']}, "
                             f"this buffer {self.capacity} / {self.act_dim}")
        if set(d["obs"]) != set(self.obs):
            raise ValueError(f"buffer checkpoint stores {sorted(d['obs'])}, this buffer {sorted(self.obs)}")
        n = d["size"]
        for k in self.obs:
            self.obs[k][:n] = d["obs"][k]
            self.next_obs[k][:n] = d["next_obs"][k]
        self.actions[:n], self.rewards[:n], self.terminated[:n] = d["actions"], d["rewards"], d["terminated"]
        if "labels" in d:
            self.labels[:n], self.has_label[:n] = d["labels"], d["has_label"]
        else:  # a checkpoint from before labels: a prior buffer's rows were labelled by their own actions
            self.labels[:n] = d["actions"] if self.labelled else 0.0
            self.has_label[:n] = 1.0 if self.labelled else 0.0
        self.ptr, self.size, self.added = d["ptr"], n, d["added"]
        self.rng.bit_generator.state = d["rng"]


def concat_batches(a: dict, b: dict) -> dict:
    """Join two sampled batches (RLPD: half from the online buffer, half from the prior one)."""
    out = {}
    for key in ("obs", "next_obs"):
        out[key] = {k: np.concatenate([a[key][k], b[key][k]]) for k in a[key]}
    for key in ("actions", "rewards", "terminated", "labels", "has_label"):
        out[key] = np.concatenate([a[key], b[key]])
    return out
