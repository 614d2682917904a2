# Stage 1 of the paper: the Mucking Agent pre-trained alone, each loading towards a random target, with the
# curriculum of three lessons (10 -> 15 -> 20 consecutive loadings per pile, pile generations 0 -> 2).
# The paper gives no lesson lengths; the thresholds below (in loadings) are this project's choice.
# Paper hyperparameters (configs/sac_paper.yaml). About 30 M steps in the paper (~125 k loadings).
kind: options
seed: 1
out_dir: runs/stage1
# hrl replaces the pile itself (the curriculum's loadings per pile): the env's own replacement rule
# (pile.loadings_per_pile) is pushed out of the way; generations are still saved every 10 loadings.
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}}}}
total_steps: 30000000
checkpoint_every: 200          # loadings
log_every: 1000
high_level: random             # the paper's controllers B and C keep this for their whole training
train_ma: true
train_mpa: false
ma: {preset: paper}
curriculum:
  - {until_loadings: 20000, loadings_per_pile: 10, max_generation: 0}
  - {until_loadings: 50000, loadings_per_pile: 15, max_generation: 1}
  - {until_loadings: 0,     loadings_per_pile: 20, max_generation: 2}
