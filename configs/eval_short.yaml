# A shortened evaluation protocol for 2-core budgets: 16 loadings, 4 consecutive loadings from each of the
# four initial piles in turn (the paper: 953 loadings, 20 per pile). Same evaluation density (2900 kg/m^3)
# and evaluation seed (kept apart from the training seeds) as configs/eval.yaml.
env: {id: lhd/Mucking-v0, kwargs: {config: env_eval, overrides: {pile: {loadings_per_pile: 1000000}}}}
ma: alc:configs/alc.yaml
positions: edge
loadings: 16
loadings_per_pile: 4
piles: [convex, concave, left_skewed, right_skewed]
density: 2900.0
seed: 12345
out_dir: runs/eval_short
