"""Environment plumbing on the kinematic test double (fake_world.FakeWorld): spaces, lifecycle,
info, the vector and rsl-rl adapters. The same checks on the coupled world are in test_coupled.py."""
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from fake_world import FakeWorld
from paper_reward import check_step_reward
from lhd_taichi.alc import ALC
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv, MuckingPositionEnv
from lhd_taichi.vector import MuckingVectorEnv, RslRlVecEnv


def _env(**over):
    cfg = load_env_config("env", over)
    return MuckingEnv(cfg, world=FakeWorld(cfg))


def test_check_env_mucking_fake():
    check_env(_env(), skip_render_check=True)


def test_check_env_position_fake():
    cfg = load_env_config("env", {"max_duration": 2.0})
    ma = MuckingEnv(cfg, world=FakeWorld(cfg))
    check_env(MuckingPositionEnv(ALC(), ma_env=ma, episode_loadings=2), skip_render_check=True)


def test_reset_options_and_errors():
    env = _env()
    obs, info = env.reset(seed=1, options={"target_y": 1.5, "pile_shape": "left_skewed", "density": 2800.0})
    assert info["pile_shape"] == "left_skewed" and info["density"] == 2800.0 and env.target_y == 1.5
    with pytest.raises(ValueError, match="target_y"):
        env.reset(options={"target_y": 9.0})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"targt_y": 0.0})
    with pytest.raises(ValueError, match="pile_shape"):
        env.reset(options={"pile_shape": "flat"})
    with pytest.raises(ValueError, match="generation 1"):
        env.reset(options={"generation": 1, "pile_shape": "convex"})
    env.reset(options={"target_y": 0.0})
    with pytest.raises(ValueError, match="4 values"):
        env.step(np.zeros(3))


def test_lifecycle_consecutive_loadings_generations_and_eval_density():
    env = _env(max_duration=1.0, pile={"loadings_per_pile": 3, "generation_every": 2})
    _, info = env.reset(seed=0, options={"pile_shape": "concave"})
    d0 = info["density"]
    assert 2500 <= d0 <= 2900 and 5 <= info["penetration_scaling"] <= 8
    idx = []
    for k in range(4):
        if k:
            _, info = env.reset()
        idx.append(info["loading_index"])
        while True:
            _, _, term, trunc, inf = env.step(np.array([1.0, 0, 0, 0]))
            if term or trunc:
                break
        assert trunc and inf["failure"] and inf["duration"] == pytest.approx(1.0)
    assert idx == [0, 1, 2, 0]            # a new pile after 3 loadings
    assert env.core.pool.available("concave") == [0, 1]  # generation 1 saved after 2 loadings
    ev = _env(evaluation=True)
    _, info = ev.reset(seed=3)
    assert info["density"] == 2900.0


@pytest.mark.parametrize("energy_penalty", [True, False])
def test_end_of_loading_info_and_reward_terms(energy_penalty):
    """Every step's reward is the paper's, computed from the measurements (paper_reward), over
    an ALC loading that fills the bucket off the target line (r_p < 1), with and without the
    energy penalty (the end bonus is checked on the coupled world, test_coupled.py)."""
    env = _env(reward={"energy_penalty": energy_penalty})
    obs, _ = env.reset(seed=0, options={"target_y": 0.5})
    alc = ALC().bind(env)
    mass_prev = env.measurements().loaded_mass
    filled = 0
    for _ in range(env.cfg.max_steps if energy_penalty else 220):
        obs, r, term, trunc, info = env.step(alc.act(obs))
        for k in ("r_p", "r_l", "C", "W", "p_w", "reward_task", "reward_energy", "reward_bonus"):
            assert k in info
        m_before = mass_prev
        mass_prev = check_step_reward(env, r, info, mass_prev)
        filled += mass_prev > m_before
        if term or trunc:
            break
    assert filled > 10, "the ALC never filled the bucket: the fill term was not exercised"
    if not energy_penalty:
        return
    assert term or trunc
    for k in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction", "flatness"):
        assert k in info
    assert info["energy"] > 0 and info["duration"] > 0


def test_vector_env_same_step_autoreset_and_rsl_rl():
    cfg = load_env_config("env", {"max_duration": 0.5})
    venv = MuckingVectorEnv(3, cfg, world=FakeWorld(cfg, n_envs=3), seed=0)
    obs, _ = venv.reset(seed=0)
    assert obs["depth"].shape == (3, 1, 36, 64) and obs["scalars"].shape == (3, 44)
    for k in range(8):
        obs, r, te, tr, info = venv.step(np.tile([0.5, 0, 0, 0], (3, 1)))
    assert tr.all() and "final_obs" in info and info["_final_obs"].all()
    assert info["final_info"]["failure"].all()
    rsl = RslRlVecEnv(MuckingVectorEnv(2, cfg, world=FakeWorld(cfg, n_envs=2), seed=1))
    from rsl_rl.env import VecEnv
    import torch
    assert isinstance(rsl, VecEnv)
    td = rsl.get_observations()
    assert td["depth"].shape == (2, 1, 36, 64) and td["policy"].shape == (2, 49)
    for k in range(8):
        td, rew, done, extras = rsl.step(torch.zeros(2, 4))
    assert done.all() and extras["time_outs"].all()
    assert extras["final_observations"]["scalars"].shape == (2, 44)
    assert "/loading/mass" in extras["log"]
    assert (rsl.episode_length_buf == 0).all()


def test_hrl_contract_members():
    env = _env()
    env.unwrapped.reset_pile(pile_shape="convex", max_generation=0, seed=0)
    img = env.unwrapped.position_observation()
    assert img.shape == (1, 44, 84) and env.unwrapped.position_observation_space.contains(img)
    assert env.unwrapped.target_y_range == (-2.5, 2.5)


def test_soil_failure_ends_loading_and_rebuilds_pile():
    env = _env()
    env.reset(seed=0, options={"target_y": 0.0, "pile_shape": "convex"})
    env.step(np.zeros(4))
    env.world.soil_error = ["soil simulation failed (test)"]
    _, _, term, trunc, info = env.step(np.zeros(4))
    assert trunc and not term and info["failure"] and "soil_error" in info
    env.world.soil_error = [None]
    env.world.h[0][:] = 0.0  # a rebuilt pile must replace this
    _, info = env.reset(options={"target_y": 0.0})
    assert info["loading_index"] == 0 and env.world.h[0].max() > 1.0


def test_pile_pool_is_bounded():
    from lhd_taichi.core import PilePool, PileRecord
    pool = PilePool(size=3)
    for k in range(10):
        pool.add(PileRecord("convex", 1, k))
    assert [r.state for r in pool.records[("convex", 1)]] == [7, 8, 9] and pool.available("convex") == [0, 1]
