# Stage 3 of the paper: MPA and MA trained together (controller A). Both start from their earlier stages:
# the MA from stage 1's full checkpoint (actor and critics), the MPA from stage 2's.
kind: options
seed: 3
out_dir: runs/stage3
# hrl replaces the pile itself (the curriculum's loadings per pile): the env's own replacement rule
# (pile.loadings_per_pile) is pushed out of the way; generations are still saved every 10 loadings.
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}}}}
total_loadings: 40000
checkpoint_every: 100
high_level: mpa
train_ma: true
train_mpa: true
init_ma: runs/stage1/checkpoints/last.pt
init_mpa: runs/stage2/checkpoints/last.pt
ma: {preset: paper}
mpa:
  preset: paper
  sac: {buffer_size: 100000, learning_starts: 256, gamma: 0.95}   # per loading: a horizon of ~20 loadings, one pile's life
  net: {image_fc: [128, 128, 128], vector_fc: [], trunk_fc: [128]}
curriculum:
  - {until_loadings: 0, loadings_per_pile: 20, max_generation: 2}
