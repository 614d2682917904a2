# Fewer samples than the paper (../shared/reference/learning.md): lr 3e-4, automatic entropy tuning towards
# -|A|, DroQ critics (dropout 0.01 + LayerNorm) with several updates per environment step, the actor once
# per step, running normalisation of the scalar branch. RLPD (half of each batch from admittance-controller
# loadings) is switched on in a train config with sac.prior_fraction: 0.5 and prior_controller: alc:...
sac:
  gamma: 0.995
  tau: 0.005
  batch_size: 256
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  alpha_lr: 3.0e-4
  init_alpha: 0.2
  autotune: true
  buffer_size: 300000
  learning_starts: 1000
  updates_per_step: 4
  policy_frequency: 4
  target_frequency: 1
  critic_dropout: 0.01
  critic_layernorm: true
net:
  conv_channels: [16, 32]
  conv_kernels: [8, 4]
  conv_strides: [4, 2]
  image_fc: [256]
  vector_fc: [256]
  trunk_fc: [256, 256]
  activation: relu
  normalize_vector: true
