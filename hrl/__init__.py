"""hrl: SAC for the Mucking Agent, the options trainer with the Mucking Position Agent above it, the
curriculum, rsl-rl PPO as an alternative, and the paper's evaluation protocol (docs/hrl.md).

Modules: config (typed configs), spaces (observation coding), networks, buffer, sac, trainer (runs,
checkpoints, plain SAC), options (the MA + MPA trainer), ppo, controllers (eval controller specs),
evaluate (`lhd eval`), envs (env construction and the loading-env contract), testing (stand-ins), cli.
"""
