# Evaluation protocol of the paper: density at the upper limit, 20 consecutive loadings per pile.
preset: train_fast
evaluation: true
pile:
  loadings_per_pile: 20
  generation_every: 10
