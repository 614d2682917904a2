kind: options
seed: 34
device: cpu
torch_threads: 1
out_dir: runs/repro_A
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
total_loadings: 3000
max_cpu_hours: 4.0
checkpoint_every: 5
policy_snapshot_every: 25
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
    critic_dropout: 0.0
    critic_layernorm: true
    grad_clip: null
    reward_scale: 1.0
    prior_fraction: 0.5
    prior_buffer_size: 20000
    bc_weight: 0.1
    sigma_min: 0.15
    n_critics: 2
    critic_subset: 0
    actor_q: min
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
    zero_init_mean: true
mpa:
  preset: fast
  sac:
    gamma: 0.95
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
    sigma_min: null
    n_critics: 2
    critic_subset: 0
    actor_q: min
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
    zero_init_mean: false
high_level: mpa
train_ma: true
train_mpa: true
ma_deterministic_when_frozen: true
init_ma: runs/repro_B/checkpoints/last.pt
init_ma_full: true
ma_controller: null
init_mpa: runs/repro_A2/checkpoints/last.pt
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
mpa_prior_controller: null
mpa_prior_loadings: 0
mpa_pretrain_updates: 0
teacher: alc:configs/alc_tuned.yaml
residual_beta: 0.5
ma_obs_extras:
- alc_action
- alc_phase
- alc_dig_time
- alc_force
- alc_ground_speed
ma_obs_exclude:
- depth
actor_lr_after_pretrain: null
freeze_normalizer_after_pretrain: true
ppo: {}
ppo_iterations: 0
