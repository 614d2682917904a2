# rsl-rl PPO (OnPolicyRunner, rsl-rl-lib 5.5.1) as an alternative trainer for the Mucking Agent.
# env.id may build an rsl-rl VecEnv directly (a batched loader adapter); a Gymnasium env is wrapped in
# hrl.ppo.GymVecEnv with ppo.vec_env.num_envs copies. Every Dict key of the observation is a group.
kind: ppo
seed: 4
out_dir: runs/ppo
env: {id: "hrl.ppo:make_lhd_vec_env", kwargs: {num_envs: 2, config: env}}
ppo_iterations: 5000
ppo:
  vec_env: {num_envs: 2, loadings_per_pile: 20}
  num_steps_per_env: 240
  save_interval: 20
  obs_groups:
    actor: [depth, lidar, scalars]
    critic: [depth, lidar, scalars]
  algorithm:
    class_name: PPO
    num_learning_epochs: 5
    num_mini_batches: 4
    clip_param: 0.2
    gamma: 0.995
    lam: 0.95
    value_loss_coef: 1.0
    entropy_coef: 0.005
    learning_rate: 3.0e-4
    max_grad_norm: 1.0
    schedule: adaptive
    desired_kl: 0.01
  actor:
    class_name: CNNModel
    hidden_dims: [256, 256, 256, 256]
    activation: elu
    obs_normalization: true
    distribution_cfg: {class_name: GaussianDistribution, init_std: 0.5}
    cnn_cfg: {output_channels: [16, 32], kernel_size: [8, 4], stride: [4, 2], activation: relu}
  critic:
    class_name: CNNModel
    hidden_dims: [256, 256, 256, 256]
    activation: elu
    obs_normalization: true
    cnn_cfg: {output_channels: [16, 32], kernel_size: [8, 4], stride: [4, 2], activation: relu}
