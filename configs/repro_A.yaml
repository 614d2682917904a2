# Controller A of the paper (issue 13), second part: the paper's stage 3, the MPA and the MA learning together.
# The MA continues configs/repro_B.yaml's run from its full checkpoint (actor, critics, optimisers, alpha,
# buffers: init_ma_full), the MPA configs/repro_A2.yaml's. Everything else as B (the MA's recipe) and A2 (the
# MPA's). Budget: 4 CPU-hours, counted apart from B's and A2's.
kind: options
seed: 34
out_dir: runs/repro_A
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}, reward: {energy_penalty: true}}}}
total_loadings: 3000
max_cpu_hours: 4.0
checkpoint_every: 5
policy_snapshot_every: 25   # snapshots/ma_policy_L<n>.pt: the policies along the run, evaluated afterwards
log_every: 200
high_level: mpa
train_ma: true
train_mpa: true
init_ma: runs/repro_B/checkpoints/last.pt
init_ma_full: true
init_mpa: runs/repro_A2/checkpoints/last.pt
teacher: alc:configs/alc_tuned.yaml
residual_beta: 0.5
ma_obs_extras: [alc_action, alc_phase, alc_dig_time, alc_force, alc_ground_speed]
ma_obs_exclude: [depth]
ma:
  preset: fast
  sac: {prior_fraction: 0.5, prior_buffer_size: 20000, bc_weight: 0.1, learning_starts: 256,
        updates_per_step: 1, policy_frequency: 1, buffer_size: 100000, target_entropy: -8.0, sigma_min: 0.15,
        critic_dropout: 0.0}
  net: {zero_init_mean: true}
mpa:
  preset: fast
  sac: {buffer_size: 5000, batch_size: 32, learning_starts: 4, updates_per_step: 16, policy_frequency: 1,
        prior_fraction: 0.5, prior_buffer_size: 1000, bc_weight: 0.4, gamma: 0.95}
  net: {image_fc: [128, 128, 128], vector_fc: [], trunk_fc: [128]}
freeze_normalizer_after_pretrain: true
curriculum:
  - {until_loadings: 0, loadings_per_pile: 20, max_generation: 2}
