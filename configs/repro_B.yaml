# Controller B of the paper (issue 13): the Mucking Agent with the energy penalty (w2 = 1e-6 /J), random positions
# (the paper's table: "B: random positions + MA"). The recipe that beat the tuned ALC in issue 12
# (configs/train_residual_B_noimage.yaml, docs/results.md "Residual SAC without the depth image"): a residual SAC
# over the tuned admittance controller, no depth image, the teacher's loadings as the RLPD prior buffer. Here on the
# 1/128 s physics step, within the issue's budget (max_cpu_hours below).
# C (configs/repro_C.yaml) is this file with only the energy penalty (w2) and out_dir changed.
kind: options
seed: 31
out_dir: runs/repro_B
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}, reward: {energy_penalty: true}}}}
total_loadings: 3000
max_cpu_hours: 3.0         # CPU time of the learner and its workers, prior loadings and pre-training included:
                           # 3 of issue 13's 10 CPU-hours, so that A's MA (this run + configs/repro_A.yaml's 4)
                           # stays within 10; B and C get the same budget (the training curve was flat from
                           # loading ~50 to 340: docs/results.md)
checkpoint_every: 5
policy_snapshot_every: 25   # snapshots/ma_policy_L<n>.pt: the policies along the run, evaluated afterwards
log_every: 200
high_level: random
train_ma: true
train_mpa: false
# the teacher: stepped every control step; its action is the residual's base and every row's BC label (0 here)
teacher: alc:configs/alc_tuned.yaml
residual_beta: 0.5
# what the ALC decides on, named (remove them for the paper's observation exactly)
ma_obs_extras: [alc_action, alc_phase, alc_dig_time, alc_force, alc_ground_speed]
ma_obs_exclude: [depth]
ma:
  preset: fast
  # sigma >= 0.15 before the tanh: beta * sigma = 0.075 of executed command, above the 0.05 joystick deadband
  # one critic and one actor update per control step: at DroQ's 4 (the preset's), the updates took 90 % of the
  # training process's time (py-spy, 16 Dec: ~0.2 s per update beside another job), ~20 online loadings in 2 CPU-h
  sac: {prior_fraction: 0.5, prior_buffer_size: 20000, bc_weight: 0.1, learning_starts: 256,
        updates_per_step: 1, policy_frequency: 1, buffer_size: 100000, target_entropy: -8.0, sigma_min: 0.15,
        critic_dropout: 0.0}
  net: {zero_init_mean: true}
# the teacher's own loadings (zero residual) fill the prior buffer; the critics learn its values offline
# (no entropy term in the targets), the actor stays at zero residual (BC towards label 0)
prior_loadings: 10
pretrain_updates: 2000
alpha_after_pretrain: 0.005
actor_warmup_updates: 1000
actor_lr_after_pretrain: 3.0e-5
freeze_normalizer_after_pretrain: true
curriculum:
  - {until_loadings: 60,  loadings_per_pile: 10, max_generation: 0}
  - {until_loadings: 150, loadings_per_pile: 15, max_generation: 1}
  - {until_loadings: 0,   loadings_per_pile: 20, max_generation: 2}
