# The paper's SAC (Backman et al., Sec. 3): batch 256, Adam lr 1e-5 (constant), gamma 0.995, one update per
# environment step, initial entropy coefficient 0.2 (tuned automatically, as in ML-Agents), replay 3e5 (MA).
# The MPA uses the same with a 1e5 buffer (set in the train configs: mpa.sac.buffer_size: 100000).
# Network: depth image -> two conv layers -> four fully connected layers of 256, joined with the scalar
# branch (four of 256). The MPA's (three of 128) is set in the train configs' mpa.net.
sac:
  gamma: 0.995
  tau: 0.005
  batch_size: 256
  actor_lr: 1.0e-5
  critic_lr: 1.0e-5
  alpha_lr: 1.0e-5
  init_alpha: 0.2
  autotune: true
  buffer_size: 300000
  learning_starts: 1000
  updates_per_step: 1
  policy_frequency: 1
  target_frequency: 1
  critic_dropout: 0.0
  critic_layernorm: false
net:
  conv_channels: [16, 32]
  conv_kernels: [8, 4]
  conv_strides: [4, 2]
  image_fc: [256, 256, 256, 256]
  vector_fc: [256, 256, 256, 256]
  trunk_fc: [256]            # one layer after the join (not in the paper, see hrl/networks.py)
  activation: relu
  normalize_vector: false
