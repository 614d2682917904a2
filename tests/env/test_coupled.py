"""The coupled world (soil_mpm + vehicle) behind the environments, on the small test pile of
configs/env_test.yaml. One world (one Taichi solver, compiled once) serves the whole module."""
import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lhd_taichi.alc import ALC
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv, MuckingPositionEnv

CFG = load_env_config("env_test")


@pytest.fixture(scope="module")
def world():
    from lhd_taichi.world import CoupledWorld
    w = CoupledWorld(CFG, n_envs=2)  # env 0 for the single-env tests; both for the batched one (last)
    yield w
    w.close()


@pytest.fixture
def env(world):
    return MuckingEnv(CFG, world=world, seed=0)


def _finite_obs(obs):
    return all(np.all(np.isfinite(np.asarray(v, dtype=np.float64))) for v in obs.values())


def test_check_env_mucking(env):
    env.reset_pile(pile_shape="convex", seed=0)
    check_env(env, skip_render_check=True)


def test_check_env_position(world):
    ma = MuckingEnv(load_env_config("env_test", {"max_duration": 1.0}), world=world, seed=0)
    check_env(MuckingPositionEnv(ALC(), ma_env=ma, episode_loadings=3), skip_render_check=True)


def test_determinism_under_seed(env):
    def run():
        env.reset_pile(pile_shape="left_skewed", seed=7)
        obs, _ = env.reset(seed=7, options={"target_y": 0.5})
        rng = np.random.default_rng(3)
        out = []
        for _ in range(40):
            a = np.array([0.8, 0.0, 0.0, 0.0]) + 0.2 * rng.uniform(-1, 1, 4)
            obs, r, te, tr, info = env.step(a)
            out.append((obs["depth"].copy(), obs["scalars"].copy(), r, info["loaded_mass"]))
        return out
    a, b = run(), run()
    for (d1, s1, r1, m1), (d2, s2, r2, m2) in zip(a, b):
        assert np.array_equal(d1, d2) and np.array_equal(s1, s2) and r1 == r2 and m1 == m2


def test_no_nan_random_rollout_and_reward_sum(env):
    env.reset_pile(pile_shape="concave", seed=1)
    obs, _ = env.reset(seed=1, options={"target_y": -0.5})
    rng = np.random.default_rng(0)
    a = np.zeros(4)
    for k in range(240):
        a = np.clip(0.8 * a + 0.6 * rng.uniform(-1, 1, 4), -1, 1)  # correlated random actions
        a[0] = abs(a[0])
        obs, r, te, tr, info = env.step(a)
        assert _finite_obs(obs) and math.isfinite(r)
        assert r == pytest.approx(info["reward_task"] + info["reward_energy"] + info["reward_bonus"], abs=1e-12)
        assert info["reward_task"] == pytest.approx(100 * info["C"] * info["W"] * info["r_p"] * info["r_l"])
        assert info["reward_energy"] == pytest.approx(-1e-6 * info["p_w"])
        if te or tr:
            obs, _ = env.reset()


def test_wall_collision_sets_C_zero(env):
    env.reset_pile(pile_shape="convex", seed=2)
    env.reset(seed=2, options={"target_y": 0.0, "start_pose": (12.0, 1.0, 0.25)})
    seen_contact = False
    for _ in range(64):
        obs, r, te, tr, info = env.step(np.array([0.6, 0.0, 0.0, 0.0]))
        if info["wall_contact"]:
            seen_contact = True
            assert info["C"] == 0.0 and info["reward_task"] == 0.0
        else:
            assert info["C"] == 1.0
    assert seen_contact, "driving at 14 deg into the side wall never touched it"


def test_wheel_spin_sets_W_zero(env):
    env.reset_pile(pile_shape="convex", seed=3)
    env.reset(seed=3, options={"target_y": 0.0})
    veh = env.world.vehicles[0]
    tip = env.measurements().bucket_tip
    veh.add_static_box([tip[0] + 1.0, 0.0, 1.5], [0.3, 4.0, 1.5], friction=0.6)  # a rigid block in front
    seen = False
    for _ in range(96):
        obs, r, te, tr, info = env.step(np.array([1.0, 0.0, 0.0, 0.0]))
        if info["wheel_spin"]:
            seen = True
            assert info["W"] == 0.0 and info["reward_task"] == 0.0
    assert seen, "full throttle against a rigid block never span a wheel"


def test_bucket_resting_in_pile_is_stable(env):
    env.reset_pile(pile_shape="convex", seed=4)
    obs, _ = env.reset(seed=4, options={"target_y": 0.0})
    toe = CFG.pile.toe_x
    for _ in range(200):  # drive in with the bucket low until the tip is 1 m into the pile
        m = env.measurements()
        if m.bucket_tip[0] > toe + 1.0:
            break
        env.step(np.array([0.6, -0.3 if m.lift_frac > 0.03 else 0.0, 0.0, 0.0]))
    assert env.measurements().bucket_tip[0] > toe + 1.0
    for _ in range(8):
        env.step(np.zeros(4))  # let the machine come to rest
    z, fz = [], []
    for _ in range(32):  # 2 s at rest
        env.step(np.zeros(4))
        m = env.measurements()
        z.append(m.bucket_tip[2]); fz.append(m.soil_force[2])
    z, fz = np.array(z), np.array(fz)
    assert abs(z[-1] - z[0]) < 0.02, f"bucket drifted {z[-1] - z[0]:.3f} m while resting"
    assert np.std(np.diff(z)) < 0.005, "bucket height oscillates"
    assert np.all(np.isfinite(fz)) and np.std(fz) < 0.25 * max(np.abs(fz).mean(), 2e3), f"soil force oscillates: {fz}"


def test_alc_loading_mass_and_end_info(env):
    env.reset_pile(pile_shape="convex", seed=5)
    obs, _ = env.reset(seed=5, options={"target_y": 0.0})
    alc = ALC().bind(env)
    alc.reset(0.0)
    for _ in range(CFG.max_steps):
        obs, r, te, tr, info = env.step(alc.act(obs))
        if te or tr:
            break
    assert te or tr
    for k in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction", "flatness"):
        assert k in info, k
    assert 0.0 < info["mass"] < CFG.capacity, info["mass"]
    assert info["duration"] > 0 and info["energy"] > 0 and math.isfinite(info["position_error"])
    assert info["fill_fraction"] == pytest.approx(info["mass"] / CFG.capacity)
    # the next loading starts from the same pile with an empty bucket at the start pose
    obs, info2 = env.reset(options={"target_y": 0.0})
    assert info2["loading_index"] == 1 and env.measurements().loaded_mass == 0.0


def test_reset_clears_spill_where_the_bucket_lands(env, world, monkeypatch):
    """A reset teleports the bucket: soil lying inside its plates there is cleared (not thrown out)."""
    from lhd_common.geometry import quat_to_matrix
    env.reset(seed=0, options={"target_y": 0.0})
    pos, quat = world.vehicles[0].bucket_pose()
    R = quat_to_matrix(quat)
    part = world.tool.parts[0]
    pts = np.array([pos + R @ np.asarray(part.center), pos + np.array([-3.0, 0.0, 2.0])])
    monkeypatch.setattr(world, "_positions", lambda i: pts)
    assert world._in_tool_mask(0).tolist() == [True, False]
    assert world._in_tool_mask(0, margin=10.0).tolist() == [True, True]


def test_soil_blow_up_ends_loading_and_rebuilds_pile(env, world):
    env.reset_pile(pile_shape="convex", seed=6)
    env.reset(seed=6, options={"target_y": 0.0})
    env.step(np.zeros(4))
    vs = world.soil.v_slice.to_numpy()
    vs[0, :] = 0.0
    vs[0, 5] = 100.0  # what a blown-up grid looks like to the guard
    world.soil.v_slice.from_numpy(vs)
    _, _, te, tr, info = env.step(np.zeros(4))
    assert tr and not te and info["failure"] and "blow-up" in info["soil_error"]
    assert world.soil.particle_count(0) == 0
    _, info = env.reset(options={"target_y": 0.0})
    assert world.soil.particle_count(0) > 0 and info["loading_index"] == 0


def test_batched_envs_share_one_world(world):
    from lhd_taichi.vector import MuckingVectorEnv, RslRlVecEnv
    cfg = load_env_config("env_test", {"max_duration": 0.5})
    venv = MuckingVectorEnv(2, cfg, world=world, seed=11)
    obs, info = venv.reset(seed=11, options={"target_y": 0.0, "pile_shape": "convex"})
    assert obs["depth"].shape == (2, 1, 36, 64) and world.soil.particle_count(1) > 0
    acts = np.array([[0.8, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    for k in range(8):
        obs, r, te, tr, info = venv.step(acts)
        assert all(np.all(np.isfinite(v)) for v in obs.values())
    assert tr.all() and info["_final_obs"].all()  # 0.5 s = 8 steps: both loadings end, SAME_STEP reset
    # the moving loader (env 0) went further than the idle one (env 1): the slots are independent
    d = info["final_info"]["time"]
    assert np.allclose(d, 0.5)
    x0, x1 = world.vehicles[0].front_frame_pose()[0][0], world.vehicles[1].front_frame_pose()[0][0]
    assert abs(x0 - x1) < 1e-6  # both were reset to the start pose by the autoreset
    fo = info["final_obs"]
    assert not np.array_equal(fo[0]["scalars"], fo[1]["scalars"])
    rsl = RslRlVecEnv(venv)
    td = rsl.get_observations()
    assert td["policy"].shape == (2, 49)
    import torch
    td, rew, done, extras = rsl.step(torch.zeros(2, 4))
    assert rew.shape == (2,) and not done.any()
