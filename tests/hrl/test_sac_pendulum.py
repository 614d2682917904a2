"""SAC learns Pendulum-v1 (apart from the loader): configs/train_pendulum.yaml, 4000 steps, about 120 CPU-s on one thread.

A random policy scores about -1200 per episode; the threshold -400 is far outside what it reaches.
"""
import numpy as np
import gymnasium as gym

from hrl.config import load_train_config
from hrl.trainer import SACTrainer

THRESHOLD = -400.0


def _random_baseline(episodes=5):
    env = gym.make("Pendulum-v1")
    env.action_space.seed(0)
    rets = []
    for e in range(episodes):
        env.reset(seed=1000 + e)
        done, ret = False, 0.0
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            ret, done = ret + r, term or trunc
        rets.append(ret)
    return float(np.mean(rets))


def _greedy_return(agent, episodes=5):
    env = gym.make("Pendulum-v1")
    rets = []
    for e in range(episodes):
        obs, _ = env.reset(seed=5000 + e)
        done, ret = False, 0.0
        while not done:
            obs, r, term, trunc, _ = env.step(agent.act(agent.encode(obs), deterministic=True))
            ret, done = ret + r, term or trunc
        rets.append(ret)
    return float(np.mean(rets))


def test_sac_learns_pendulum(tmp_path):
    cfg = load_train_config("train_pendulum", {"out_dir": str(tmp_path / "pend"), "progress": False})
    assert cfg.total_steps == 4000
    tr = SACTrainer(cfg)
    result = tr.train()
    baseline = _random_baseline()
    greedy = _greedy_return(tr.agent)
    print(f"pendulum: last-5 training return {result['mean_return_last5']:.1f}, greedy {greedy:.1f}, "
          f"random {baseline:.1f}, wall {result['wall_s']:.1f} s, cpu {result['cpu_s']:.1f} s")
    assert baseline < -900.0
    assert result["mean_return_last5"] > THRESHOLD
    assert greedy > THRESHOLD
    assert result["steps"] >= 4000 and result["cpu_s"] > 0
