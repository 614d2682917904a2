# Stage 1 with the sample-efficient preset (configs/sac_fast.yaml: lr 3e-4, DroQ critics, 4 updates per
# step) and RLPD: half of every batch from admittance-controller loadings (lhd_taichi/alc.py).
kind: options
seed: 1
out_dir: runs/stage1_fast
# hrl replaces the pile itself (the curriculum's loadings per pile): the env's own replacement rule
# (pile.loadings_per_pile) is pushed out of the way; generations are still saved every 10 loadings.
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}}}}
total_steps: 2000000
checkpoint_every: 100
log_every: 1000
high_level: random
train_ma: true
train_mpa: false
ma:
  preset: fast
  sac: {prior_fraction: 0.5, prior_buffer_size: 100000}
prior_controller: alc:configs/alc.yaml
prior_loadings: 200
curriculum:
  - {until_loadings: 2000, loadings_per_pile: 10, max_generation: 0}
  - {until_loadings: 5000, loadings_per_pile: 15, max_generation: 1}
  - {until_loadings: 0,    loadings_per_pile: 20, max_generation: 2}
