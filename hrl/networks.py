"""The networks of one SAC agent (the paper's architecture, sizes from `NetConfig`).

    image key(s) -> CNN (rsl_rl.modules.CNN) -> fully connected `image_fc` --\
    vector part -> fully connected `vector_fc` ------------------------------+-> concat -> `trunk_fc` -> head
    (a critic: the action) -------------------------------------------------/

The paper's MA: two convolutional layers, then four fully connected layers of 256, joined with the final
layer of the scalar branch (four of 256); the MPA: the same with three layers of 128 (configs/sac_*.yaml).
The paper names no layer after the join; at least one (`trunk_fc`) is required here, since a critic whose
action joins only at a linear head would be additive, Q = f(image) + g(scalars, action): it could not let
what the camera sees change which action is best.

rsl_rl's `MLP` always ends in a bare output layer and has no LayerNorm or dropout, which DroQ-style critics
need; `fc_stack` below is the ten-line replacement. The CNN is rsl_rl's.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn as nn
from rsl_rl.modules import CNN
from rsl_rl.utils import resolve_nn_activation

from hrl.config import NetConfig
from hrl.spaces import ObsCodec

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def fc_stack(in_dim: int, dims: list[int], activation: str, layernorm: bool = False, dropout: float = 0.0) -> nn.Sequential:
    """Linear -> [Dropout] -> [LayerNorm] -> activation, for each width in dims (DroQ's order)."""
    layers: list[nn.Module] = []
    for d in dims:
        layers.append(nn.Linear(in_dim, d))
        if dropout > 0:
            layers.append(nn.Dropout(dropout))
        if layernorm:
            layers.append(nn.LayerNorm(d))
        layers.append(resolve_nn_activation(activation))
        in_dim = d
    return nn.Sequential(*layers)


class Encoder(nn.Module):
    """Image branch(es) + vector branch, joined by concatenation, then the trunk."""

    def __init__(self, codec: ObsCodec, net: NetConfig, extra_join: int = 0,
                 layernorm: bool = False, dropout: float = 0.0):
        super().__init__()
        self.cnns = nn.ModuleList()
        self.image_fcs = nn.ModuleList()
        joined = 0
        for k in codec.images:
            cnn = CNN(input_dim=k.shape[1:], input_channels=k.shape[0], output_channels=list(net.conv_channels),
                      kernel_size=list(net.conv_kernels), stride=list(net.conv_strides), activation=net.activation)
            fc = fc_stack(int(cnn.output_dim), list(net.image_fc), net.activation, layernorm, dropout)
            self.cnns.append(cnn)
            self.image_fcs.append(fc)
            joined += net.image_fc[-1] if net.image_fc else int(cnn.output_dim)
        vec_in = codec.vector_dim
        self.vector_fc = fc_stack(vec_in, list(net.vector_fc), net.activation, layernorm, dropout) if vec_in else None
        if vec_in:
            joined += net.vector_fc[-1] if net.vector_fc else vec_in
        if joined == 0:
            raise ValueError("the observation has neither image nor vector parts")
        joined += extra_join
        self.trunk = fc_stack(joined, list(net.trunk_fc), net.activation, layernorm, dropout)
        self.out_dim = net.trunk_fc[-1] if net.trunk_fc else joined

    def forward(self, obs: dict, extra: torch.Tensor | None = None) -> torch.Tensor:
        parts = [fc(cnn(img)) for cnn, fc, img in zip(self.cnns, self.image_fcs, obs["images"])]
        if self.vector_fc is not None:
            parts.append(self.vector_fc(obs["vec"]))
        if extra is not None:
            parts.append(extra)
        return self.trunk(torch.cat(parts, dim=-1))


class Actor(nn.Module):
    """Squashed Gaussian policy: a = low + (tanh(u) + 1) / 2 * (high - low), u ~ N(mu, sigma)."""

    def __init__(self, codec: ObsCodec, net: NetConfig, action_low, action_high, sigma_min: float | None = None):
        super().__init__()
        self.encoder = Encoder(codec, net)
        act_dim = len(action_low)
        self.mean = nn.Linear(self.encoder.out_dim, act_dim)
        if net.zero_init_mean:  # mu(s) = 0 for every s at the start: a residual policy starts exactly at its base
            nn.init.zeros_(self.mean.weight)
            nn.init.zeros_(self.mean.bias)
        self.log_std = nn.Linear(self.encoder.out_dim, act_dim)
        # the sigma floor: the soft clamp below keeps log sigma strictly above log_std_min
        self.log_std_min = float(np.log(sigma_min)) if sigma_min is not None else LOG_STD_MIN
        if self.log_std_min >= LOG_STD_MAX:
            raise ValueError(f"sigma_min {sigma_min} is above the ceiling exp({LOG_STD_MAX})")
        low = torch.as_tensor(action_low, dtype=torch.float32)
        high = torch.as_tensor(action_high, dtype=torch.float32)
        self.register_buffer("action_scale", (high - low) / 2.0)
        self.register_buffer("action_bias", (high + low) / 2.0)

    def forward(self, obs: dict) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.encoder(obs)
        log_std = torch.tanh(self.log_std(h))
        log_std = self.log_std_min + 0.5 * (LOG_STD_MAX - self.log_std_min) * (log_std + 1)  # CleanRL's soft clamp
        return self.mean(h), log_std

    def sample(self, obs: dict) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(action, log-probability, deterministic action) with the tanh change of variables."""
        mean, log_std = self(obs)
        normal = torch.distributions.Normal(mean, log_std.exp())
        u = normal.rsample()
        y = torch.tanh(u)
        action = y * self.action_scale + self.action_bias
        log_prob = normal.log_prob(u) - torch.log(self.action_scale * (1 - y.pow(2)) + 1e-6)
        return action, log_prob.sum(-1, keepdim=True), torch.tanh(mean) * self.action_scale + self.action_bias


class QNetwork(nn.Module):
    def __init__(self, codec: ObsCodec, net: NetConfig, act_dim: int, layernorm: bool, dropout: float):
        super().__init__()
        self.encoder = Encoder(codec, net, extra_join=act_dim, layernorm=layernorm, dropout=dropout)
        self.head = nn.Linear(self.encoder.out_dim, 1)

    def forward(self, obs: dict, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.encoder(obs, action))
