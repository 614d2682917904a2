# The paper's evaluation protocol (lhd eval): 953 loadings, sequences of 20 consecutive loadings from each
# of the four initial piles in turn, the pile reset after 20, density at the upper limit (2900 kg/m^3).
# Choose the controller on the command line: --ma sac:runs/stage3 --positions mpa:runs/stage3 (A),
# --ma sac:runs/stage1 --positions random (B), --ma alc:configs/alc.yaml --positions edge (the ALC's rule),
# --positions fixed:0.0 ...
env: {id: lhd/Mucking-v0, kwargs: {config: env_eval, overrides: {pile: {loadings_per_pile: 1000000}}}}
ma: alc:configs/alc.yaml
positions: random
loadings: 953
loadings_per_pile: 20
piles: [convex, concave, left_skewed, right_skewed]
density: 2900.0
seed: 12345
out_dir: runs/eval
