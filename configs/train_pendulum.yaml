# SAC sanity check apart from the loader: Gymnasium's Pendulum-v1 (random policy: about -1200 per episode).
# tests/hrl/test_sac_pendulum.py runs exactly this and requires a mean return over the last 5 training
# episodes better than -400 (measured: about -100 to -240 at 4000 steps; 2026-12-16: -103.0, 120 CPU-s on one
# thread with fused Adam, 138 s without).
kind: sac
seed: 0
out_dir: runs/pendulum
env: {id: Pendulum-v1}
total_steps: 4000
checkpoint_every: 2000
log_every: 200
ma:
  preset: fast
  sac: {gamma: 0.99, batch_size: 128, learning_starts: 1000, updates_per_step: 2, policy_frequency: 2}
  net: {vector_fc: [], trunk_fc: [128, 128], normalize_vector: false}
