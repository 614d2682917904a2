# Stage 2 of the paper: the Mucking Position Agent trained with the pre-trained MA frozen (deterministic).
# One MPA transition per loading (SMDP), reward l * s, gamma 0.95 per loading (the paper's 0.995 spans ~200 loadings of a pile that lives 20), buffer 1e5, network
# conv x2 -> three fully connected layers of 128 (the paper's MPA).
kind: options
seed: 2
out_dir: runs/stage2
# hrl replaces the pile itself (the curriculum's loadings per pile): the env's own replacement rule
# (pile.loadings_per_pile) is pushed out of the way; generations are still saved every 10 loadings.
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}}}}
total_loadings: 20000
checkpoint_every: 100
high_level: mpa
train_ma: false
train_mpa: true
init_ma: runs/stage1/ma_policy.pt
ma: {preset: paper}
mpa:
  preset: paper
  sac: {buffer_size: 100000, learning_starts: 256, gamma: 0.95}   # per loading: a horizon of ~20 loadings, one pile's life
  net: {image_fc: [128, 128, 128], vector_fc: [], trunk_fc: [128]}
curriculum:
  - {until_loadings: 0, loadings_per_pile: 20, max_generation: 2}
