# Controller A of the paper: the Mucking Position Agent (MPA) above controller B's Mucking Agent. The paper's
# stage 3 trains both together; here the MA is frozen (stage 2 of the paper), because B's own online SAC updates
# degraded its loadings within 5 loadings of the actor starting to move (docs/results.md). The MPA follows the
# same recipe as the MA's: the first 10 loadings dig where the ALC's edge rule says (mpa_prior_controller), those
# SMDP transitions (reward l * s) are the MPA's prior buffer, 500 behaviour-cloning updates follow, then the
# MPA chooses itself (SAC, 16 updates per loading, half of each batch from the prior, TD3+BC term).
kind: options
seed: 13
out_dir: runs/A
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}, reward: {energy_penalty: true}}}}
total_loadings: 2000
checkpoint_every: 5
log_every: 200
high_level: mpa
train_ma: false
train_mpa: true
init_ma: runs/B/checkpoints/last.pt
ma:
  preset: fast
  sac: {prior_fraction: 0.5, prior_buffer_size: 20000, bc_weight: 0.4, learning_starts: 256,
        updates_per_step: 1, policy_frequency: 1, buffer_size: 100000, target_entropy: -8.0}
mpa:
  preset: fast
  sac: {buffer_size: 5000, batch_size: 32, learning_starts: 4, updates_per_step: 16, policy_frequency: 1,
        prior_fraction: 0.5, prior_buffer_size: 1000, bc_weight: 0.4,
        gamma: 0.95}   # per loading: ~20 loadings, a pile's life (models/A was trained with 0.995)
  net: {image_fc: [128, 128, 128], vector_fc: [], trunk_fc: [128]}
mpa_prior_controller: edge
mpa_prior_loadings: 10
mpa_pretrain_updates: 500
curriculum:
  - {until_loadings: 0, loadings_per_pile: 20, max_generation: 2}
