kind: options
seed: 13
device: cpu
torch_threads: 1
out_dir: runs/A
env:
  id: lhd/Mucking-v0
  kwargs:
    config: env
    overrides:
      pile:
        loadings_per_pile: 1000000
      reward:
        energy_penalty: true
  max_episode_steps: null
total_steps: 0
total_loadings: 2000
checkpoint_every: 5
log_every: 200
progress: false
ma:
  preset: fast
  sac:
    gamma: 0.995
    tau: 0.005
    batch_size: 256
    actor_lr: 0.0003
    critic_lr: 0.0003
    alpha_lr: 0.0003
    init_alpha: 0.2
    autotune: true
    target_entropy: -8.0
    buffer_size: 100000
    learning_starts: 256
    updates_per_step: 1
    policy_frequency: 1
    target_frequency: 1
    critic_dropout: 0.01
    critic_layernorm: true
    grad_clip: null
    reward_scale: 1.0
    prior_fraction: 0.5
    prior_buffer_size: 20000
    bc_weight: 0.4
  net:
    conv_channels:
    - 16
    - 32
    conv_kernels:
    - 8
    - 4
    conv_strides:
    - 4
    - 2
    image_fc:
    - 256
    vector_fc:
    - 256
    trunk_fc:
    - 256
    - 256
    activation: relu
    normalize_vector: true
mpa:
  preset: fast
  sac:
    gamma: 0.995
    tau: 0.005
    batch_size: 32
    actor_lr: 0.0003
    critic_lr: 0.0003
    alpha_lr: 0.0003
    init_alpha: 0.2
    autotune: true
    target_entropy: null
    buffer_size: 5000
    learning_starts: 4
    updates_per_step: 16
    policy_frequency: 1
    target_frequency: 1
    critic_dropout: 0.01
    critic_layernorm: true
    grad_clip: null
    reward_scale: 1.0
    prior_fraction: 0.5
    prior_buffer_size: 1000
    bc_weight: 0.4
  net:
    conv_channels:
    - 16
    - 32
    conv_kernels:
    - 8
    - 4
    conv_strides:
    - 4
    - 2
    image_fc:
    - 128
    - 128
    - 128
    vector_fc: []
    trunk_fc:
    - 128
    activation: relu
    normalize_vector: true
high_level: mpa
train_ma: false
train_mpa: true
ma_deterministic_when_frozen: true
init_ma: runs/B/checkpoints/last.pt
init_ma_full: false
ma_controller: null
init_mpa: null
target_y_range:
- -2.75
- 2.75
curriculum:
- until_loadings: 0
  loadings_per_pile: 20
  max_generation: 2
density: null
prior_controller: null
prior_loadings: 0
pretrain_updates: 0
dagger_rounds: 0
pretrain_final_updates: 0
alpha_after_pretrain: null
actor_warmup_updates: 0
dagger_loadings: 0
dagger_beta: 0.5
dagger_beta_decay: 1.0
dagger_max_steps: 0
mpa_prior_controller: edge
mpa_prior_loadings: 10
mpa_pretrain_updates: 500
ppo: {}
ppo_iterations: 0
