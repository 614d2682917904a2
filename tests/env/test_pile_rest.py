"""A loaded pile is at rest (issue 11's determinism, Gymnasium's check_env): the world's settled pile is saved as
terrain and loaded without a balance check, so nothing in it moves until the bucket comes. Before (with sleep.v_wake
0.2) the balance check woke 136 surface particles of env_test's pile at every load, which slumped by millimetres for
two control steps: a reset(seed) after a step then met another pile, and check_env failed in 2 of 8 runs."""
import numpy as np

from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv


def test_a_loaded_pile_stays_at_rest_while_the_loader_is_away():
    env = MuckingEnv(load_env_config("env_test"), seed=0)
    try:
        env.reset(seed=123)
        soil = env.world.soil
        x0 = soil.export(0)["x"].copy()
        obs = []
        for _ in range(2):  # the same seeded start twice, a few steps each: the loader is metres from the pile
            env.reset(seed=123)
            for k in range(4):
                o, *_ = env.step(np.array([0.5, 0.2, -0.2, 0.1]))
                assert soil.active_count(0) == 0, k
            obs.append(o)
        assert np.array_equal(soil.export(0)["x"], x0)  # not a particle moved
        for key in ("depth", "lidar"):
            assert np.array_equal(obs[0][key], obs[1][key]), key
    finally:
        env.close()
