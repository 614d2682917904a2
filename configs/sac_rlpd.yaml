# RLPD as published (Ball, Smith, Kostrikov, Levine 2023, "Efficient online RL with offline data"): symmetric
# sampling (half of each batch from the prior buffer), an ensemble of 10 critics whose target takes the minimum
# of a random 2 of them, LayerNorm in the critics, an update-to-data ratio of 10 (10 critic updates per
# environment step, the actor once per step, on the ensemble mean), lr 3e-4, batch 256. The prior buffer is
# filled by a train config's prior_controller (or teacher) and prior_loadings.
sac:
  gamma: 0.995
  tau: 0.005
  batch_size: 256
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  alpha_lr: 3.0e-4
  init_alpha: 0.1
  autotune: true
  buffer_size: 300000
  learning_starts: 256
  updates_per_step: 10
  policy_frequency: 10
  target_frequency: 1
  critic_dropout: 0.0
  critic_layernorm: true
  prior_fraction: 0.5
  n_critics: 10
  critic_subset: 2
  actor_q: mean
net:
  conv_channels: [16, 32]
  conv_kernels: [8, 4]
  conv_strides: [4, 2]
  image_fc: [256]
  vector_fc: [256]
  trunk_fc: [256, 256]
  activation: relu
  normalize_vector: true
