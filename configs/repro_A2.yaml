# Controller A of the paper (issue 13), first part: the Mucking Position Agent (MPA) learning above controller B's
# Mucking Agent, the MA frozen (the paper's stage 2; stage 3, both learning: configs/repro_A.yaml). The MA is
# configs/repro_B.yaml's run (the residual over the tuned ALC, no depth image): its teacher, residual and
# observation must be B's (the trainer checks). The MPA follows the MA's recipe: its first 10 loadings dig where the
# ALC's edge rule says (mpa_prior_controller), those SMDP transitions (reward l * s) are its prior buffer, 500
# behaviour-cloning updates follow, then SAC (16 updates per loading, half of each batch from the prior, TD3+BC).
# Budget: 3 CPU-hours (the learner's and its Ray workers'), counted apart from B's.
kind: options
seed: 33
out_dir: runs/repro_A2
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}, reward: {energy_penalty: true}}}}
total_loadings: 3000
max_cpu_hours: 3.0
checkpoint_every: 5
policy_snapshot_every: 25   # snapshots/ma_policy_L<n>.pt: the policies along the run, evaluated afterwards
log_every: 200
high_level: mpa
train_ma: false
train_mpa: true
init_ma: runs/repro_B/ma_policy.pt
teacher: alc:configs/alc_tuned.yaml
residual_beta: 0.5
ma_obs_extras: [alc_action, alc_phase, alc_dig_time, alc_force, alc_ground_speed]
ma_obs_exclude: [depth]
ma: {preset: fast}
mpa:
  preset: fast
  sac: {buffer_size: 5000, batch_size: 32, learning_starts: 4, updates_per_step: 16, policy_frequency: 1,
        prior_fraction: 0.5, prior_buffer_size: 1000, bc_weight: 0.4,
        gamma: 0.95}   # per loading: ~20 loadings, a pile's life
  net: {image_fc: [128, 128, 128], vector_fc: [], trunk_fc: [128]}
mpa_prior_controller: edge
mpa_prior_loadings: 10
mpa_pretrain_updates: 500
curriculum:
  - {until_loadings: 0, loadings_per_pile: 20, max_generation: 2}
