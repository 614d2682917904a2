# Controller C of the paper: the Mucking Agent WITHOUT the energy penalty (w2 = 0), digging at random
# positions (stage 1 continued). This project's sample-efficient recipe, because the paper's 30 M steps are
# ~2000 CPU-hours here (docs/hrl.md): RLPD with admittance-controller (ALC) loadings as the prior buffer,
# behaviour-cloning pre-training of the actor on them, DAgger rounds, then SAC fine-tuning with a TD3+BC term.
kind: options
seed: 12
out_dir: runs/C
env: {id: lhd/Mucking-v0, kwargs: {config: env, overrides: {pile: {loadings_per_pile: 1000000}, reward: {energy_penalty: false}}}}
total_loadings: 2000
checkpoint_every: 5
log_every: 200
high_level: random
train_ma: true
train_mpa: false
ma:
  preset: fast
  sac: {prior_fraction: 0.5, prior_buffer_size: 20000, bc_weight: 0.4, learning_starts: 256,
        updates_per_step: 1, policy_frequency: 1, buffer_size: 100000,
        target_entropy: -8.0}
prior_controller: alc:configs/alc.yaml
prior_loadings: 20
pretrain_updates: 2000
pretrain_final_updates: 1500
# online: alpha restarts at 0.005 with a target entropy of -8 (exploration noise of a few % of the command range),
# and the critics learn the clone's values for 1500 updates before the actor moves
alpha_after_pretrain: 0.005
actor_warmup_updates: 1500
# behaviour cloning alone drifts off the demonstrations' states and stalls in the pile (docs/results.md):
# four DAgger rounds of 6 loadings (cut at 20 s), the ALC acting at a share beta of the steps, each followed by
# 2000 more updates. beta = 0.5 * 0.7071^r (0.5, 0.35, 0.25, 0.18); this run's rounds 0 and 1 ran at 0.5 (the
# decay was added after them, when the clone still stalled in the pile on its own)
dagger_rounds: 4
dagger_loadings: 6
dagger_beta: 0.5
dagger_beta_decay: 0.7071
dagger_max_steps: 320
# the paper's lessons (10 -> 15 -> 20 loadings per pile, generations 0 -> 2), shortened to this budget
curriculum:
  - {until_loadings: 60,  loadings_per_pile: 10, max_generation: 0}
  - {until_loadings: 150, loadings_per_pile: 15, max_generation: 1}
  - {until_loadings: 0,   loadings_per_pile: 20, max_generation: 2}
