"""The coupled world (soil_mpm + vehicle) behind the environments, on the small test pile of
configs/env_test.yaml. One world (one Taichi solver, compiled once) serves the whole module."""
import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lhd_taichi.alc import ALC
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv, MuckingPositionEnv
from paper_reward import check_step_reward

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
    mass_prev = env.measurements().loaded_mass
    for k in range(240):
        a = np.clip(0.8 * a + 0.6 * rng.uniform(-1, 1, 4), -1, 1)  # correlated random actions
        a[0] = abs(a[0])
        obs, r, te, tr, info = env.step(a)
        assert _finite_obs(obs) and math.isfinite(r)
        mass_prev = check_step_reward(env, r, info, mass_prev)  # the paper's equations, from the measurements
        if te or tr:
            obs, _ = env.reset()
            mass_prev = env.measurements().loaded_mass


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


def _bucket_floor_force(veh) -> float:
    """Normal force of PyBullet's drift floor on the bucket link, N."""
    return float(sum(c[9] for c in veh._p_contacts(veh.body, veh.floor) if c[3] == veh.link["bucket"]))


@pytest.fixture(scope="module")
def held_bucket(world):
    """The bucket pushed 1 m into the pile, raised off the drift floor and held for 2 s (32 control steps):
    per control step the bucket tip's height, the soil's vertical force on the bucket, PyBullet's floor force
    on the bucket and the loaded mass (run once; the two tests below read it)."""
    env = MuckingEnv(CFG, world=world, seed=0)
    env.reset_pile(pile_shape="convex", seed=4)
    env.reset(seed=4, options={"target_y": 0.0})
    toe = CFG.pile.toe_x
    for _ in range(200):  # drive in with the bucket low until the tip is 1 m into the pile
        m = env.measurements()
        if m.bucket_tip[0] > toe + 1.0:
            break
        env.step(np.array([0.6, -0.3 if m.lift_frac > 0.03 else 0.0, 0.0, 0.0]))
    assert env.measurements().bucket_tip[0] > toe + 1.0
    for _ in range(6):
        env.step(np.array([0.0, 0.5, 0.0, 0.0]))  # raise the bucket off the floor
    for _ in range(8):
        env.step(np.zeros(4))  # let the machine come to rest
    veh = env.world.vehicles[0]
    z, fz, floor, mass = [], [], [], []
    for _ in range(32):  # 2 s at rest
        env.step(np.zeros(4))
        m = env.measurements()
        z.append(m.bucket_tip[2]); fz.append(m.soil_force[2]); floor.append(_bucket_floor_force(veh))
        mass.append(m.loaded_mass)
    z, fz, floor = np.array(z), np.array(fz), np.array(floor)
    w = np.mean(mass) * 9.81
    print(f"resting bucket: tip z {z.mean():.3f} m, soil Fz {fz.mean():.0f} +- {fz.std():.0f} N, contents "
          f"weight {w:.0f} N, floor force on the bucket max {floor.max():.0f} N")
    return {"z": z, "fz": fz, "floor": floor, "w": w}


def test_bucket_resting_in_pile_is_carried_by_the_soil(held_bucket):
    """The held bucket rests on the soil, not on PyBullet's floor: no floor contact, an upward soil force of
    the order of its contents' weight, and no drift (it fails with the soil's wrench not applied: the bucket
    then sinks onto the floor)."""
    z, fz, floor, w = (held_bucket[k] for k in ("z", "fz", "floor", "w"))
    assert floor.max() == 0.0, "the bucket rests on PyBullet's floor, not on the soil"
    assert np.all(np.isfinite(fz)) and w > 2e3, f"the bucket holds {w / 9.81:.0f} kg of soil"
    # measured: the soil under and around the held bucket pushes it up (16 kN, the contents weigh 7 kN)
    assert fz.mean() > 0.3 * w, f"soil force {fz.mean():.0f} N up on a bucket holding {w:.0f} N of soil"
    assert abs(z[-1] - z[0]) < 0.02, f"bucket drifted {z[-1] - z[0]:.3f} m while resting"


def test_held_bucket_soil_force_is_steady(held_bucket):
    """The coupling's stability: the held bucket neither shakes nor feels an oscillating soil force. It fails at
    physics_dt 1/64 s (the default until 2026-12-18: the 8 Hz mode grows, soil force std 3.3 -> 23.8 kN over 2 s)."""
    z, fz = held_bucket["z"], held_bucket["fz"]
    assert np.std(np.diff(z)) < 0.005, "bucket height oscillates"
    assert np.std(fz) < 0.25 * fz.mean(), f"soil force oscillates: {fz.round(0)}"


def test_a_pile_load_is_the_same_pile_wherever_the_bucket_was(env):
    """A pile loaded after a loading that ended with the bucket full in the face equals the same pile loaded with
    the loader at its start pose, particle for particle. Until 2026-12-16 the next reset dumped "the bucket's
    contents" at the old pose out of the new pile: a bucket-shaped hole, 22 of 9046 particles here with the
    bucket 1 m in, 362 of 9066 after an ALC loading (tests/hrl/test_ray.py)."""
    env.reset_pile(pile_shape="convex", seed=4)
    ref = env.world.soil.export(0)["x"]
    env.reset(seed=4, options={"target_y": 0.0})
    toe = CFG.pile.toe_x
    for _ in range(200):
        m = env.measurements()
        if m.bucket_tip[0] > toe + 1.0:
            break
        env.step(np.array([0.6, -0.3 if m.lift_frac > 0.03 else 0.0, 0.0, 0.0]))
    assert env.measurements().loaded_mass > 200.0  # the bucket is in the face, with soil in it
    env.reset_pile(pile_shape="convex", seed=4)
    x = env.world.soil.export(0)["x"]
    assert x.shape == ref.shape, f"the new pile has {len(x)} particles, the same pile loaded fresh {len(ref)}"
    np.testing.assert_array_equal(x, ref)
    env.reset(seed=4, options={"target_y": 0.0})
    np.testing.assert_array_equal(env.world.soil.export(0)["x"], ref)  # nothing at the start pose to clear


# the ALC's loading of the test pile (convex, seed 5): 8.36 t measured with the active-zone solver
# (4cf9296); the band is +-40 %. A loading outside it means the soil, the coupling or the ALC
# changed: re-measure and say why in the commit
ALC_MASS_KG = (5000.0, 11700.0)


def test_alc_loading_mass_and_end_info(env):
    """An ALC loading: every step's reward is the paper's (with the end bonus), the loaded mass
    lies in the measured band and is the soil in the bucket's hull, the end info adds up."""
    env.reset_pile(pile_shape="convex", seed=5)
    obs, _ = env.reset(seed=5, options={"target_y": 0.0})
    alc = ALC().bind(env)
    alc.reset(0.0)
    mass_prev = env.measurements().loaded_mass
    for _ in range(CFG.max_steps):
        obs, r, te, tr, info = env.step(alc.act(obs))
        mass_prev = check_step_reward(env, r, info, mass_prev)
        if te or tr:
            break
    assert te or tr
    for k in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction", "flatness"):
        assert k in info, k
    print(f"ALC loading: {info['mass']:.0f} kg in {info['duration']:.1f} s, end state {info['end_state']}")
    assert ALC_MASS_KG[0] <= info["mass"] <= ALC_MASS_KG[1], info["mass"]
    assert te and info["end_state"] and info["reward_bonus"] > 0, "the ALC loading did not reach its end state"
    # the loaded mass is the particles inside the bucket's hull (counted here from the positions)
    from lhd_common.geometry import quat_to_matrix
    from lhd_taichi.world import hull_halfspaces, inside_hull
    w = env.world
    pos, quat = w.vehicles[0].bucket_pose()
    local = (w.soil.export(0)["x"] - pos) @ quat_to_matrix(quat)
    n_in = int(inside_hull(local, hull_halfspaces(w.tool.hull_points)).sum())
    assert info["mass"] == pytest.approx(n_in * w.soil.particle_mass(0), rel=1e-6)
    assert info["duration"] > 0 and info["energy"] > 0 and math.isfinite(info["position_error"])
    assert info["fill_fraction"] == pytest.approx(info["mass"] / CFG.capacity)
    # the next loading starts from the same pile with an empty bucket at the start pose
    obs, info2 = env.reset(options={"target_y": 0.0})
    assert info2["loading_index"] == 1 and env.measurements().loaded_mass == 0.0


def test_reset_clears_spill_where_the_bucket_lands(env, world):
    """A reset teleports the bucket: soil lying inside its plates where it lands is removed (and
    counted in cleared_mass); soil next to it stays where it is."""
    from lhd_common.geometry import quat_to_matrix
    env.reset_pile(pile_shape="convex", seed=0)
    env.reset(seed=0, options={"target_y": 0.0})
    pos, quat = world.vehicles[0].bucket_pose()
    R = quat_to_matrix(quat)
    u = np.array([[a, b, c] for a in (-0.5, 0.0, 0.5) for b in (-0.5, 0.0, 0.5) for c in (-0.5, 0.0, 0.5)])
    spill = np.concatenate([pos + (np.asarray(p.center) + u * np.asarray(p.half_extents)
                                   @ quat_to_matrix(np.asarray(p.quat, float)).T) @ R.T for p in world.tool.parts])
    spill = spill[spill[:, 2] > 0.01]  # inside the soil domain (above the floor)
    assert len(spill) > 20
    beside = pos + np.array([0.0, 3.0, 0.0]) + u * 0.2  # 3 m to the side of the bucket
    beside[:, 2] = np.clip(beside[:, 2], 0.2, None)
    for _ in range(24):  # drive 1.5 s forward: the bucket leaves its start pose, far from the pile
        env.step(np.array([0.8, 0.0, 0.0, 0.0]))
    assert np.linalg.norm(world.vehicles[0].bucket_pose()[0] - pos) > 1.0
    d = world.soil.export(0)
    n_pile = len(d["x"])
    x = np.concatenate([d["x"], spill, beside])
    z3 = np.zeros((len(spill) + len(beside), 3))
    world.soil.set_particles(0, x, np.concatenate([d["v"], z3]),
                             np.concatenate([d["stress"], np.zeros((len(z3), 3, 3))]),
                             np.concatenate([d["J"], np.ones(len(z3))]), np.concatenate([d["C"], np.zeros((len(z3), 3, 3))]),
                             np.concatenate([d["state"], np.zeros(len(z3), dtype=d["state"].dtype)]))
    world._invalidate()
    pm = world.soil.particle_mass(0)
    m_dump = world.loaded_mass(0)  # spill inside the moved bucket's hull: dumped by the reset, not "cleared"
    cleared0 = float(world.cleared_mass[0])
    env.reset(options={"target_y": 0.0})
    assert np.allclose(world.vehicles[0].bucket_pose()[0], pos, atol=1e-6), "the reset put the bucket elsewhere"
    after = world.soil.export(0)["x"]
    assert len(after) == n_pile + len(beside), f"{n_pile + len(spill) + len(beside) - len(after)} removed, {len(spill)} spilled"
    assert float(world.cleared_mass[0]) - cleared0 + m_dump == pytest.approx(len(spill) * pm)
    assert np.allclose(after[-len(beside):], beside, atol=1e-3), "soil beside the bucket was moved or removed"


def test_soil_blow_up_ends_loading_and_rebuilds_pile(env, world, monkeypatch):
    env.reset_pile(pile_shape="convex", seed=6)
    env.reset(seed=6, options={"target_y": 0.0})
    env.step(np.zeros(4))
    real = world.soil.max_grid_speed

    def blown_up():  # what a blown-up grid looks like to the guard: env 0's grid at 100 m/s
        v = real()
        v[0] = 100.0
        return v
    monkeypatch.setattr(world.soil, "max_grid_speed", blown_up)
    _, _, te, tr, info = env.step(np.zeros(4))
    monkeypatch.setattr(world.soil, "max_grid_speed", real)
    assert tr and not te and info["failure"] and "blow-up" in info["soil_error"]
    assert world.soil.particle_count(0) == 0
    _, info = env.reset(options={"target_y": 0.0})
    assert world.soil.particle_count(0) > 0 and info["loading_index"] == 0


def test_one_fast_soil_step_is_not_a_blow_up(env, world, monkeypatch):
    """A single soil step above the guard's speed that decays (a light node flung by a lone stressed particle after a
    reset: 37, 18, 8 m/s seen, every particle below 2 m/s) keeps the loading and the pile; two fast steps in a row
    do too, three end it, and one step above BLOWUP_SPEED ends it at once."""
    env.reset_pile(pile_shape="convex", seed=6)
    env.reset(seed=6, options={"target_y": 0.0})
    env.step(np.zeros(4))
    real = world.soil.max_grid_speed
    n0 = world.soil.particle_count(0)

    def speeds(seq):
        it = iter(seq)

        def f():
            v = real()
            v[0] = next(it, v[0])
            return v
        return f
    monkeypatch.setattr(world.soil, "max_grid_speed", speeds([37.0, 17.5, 8.3, 40.0, 45.0, 5.0]))
    _, _, te, tr, info = env.step(np.zeros(4))  # 8 soil steps: 37, 17.5, 8.3, 40, 45, then the real speeds
    assert "soil_error" not in info and world.soil.particle_count(0) == n0
    monkeypatch.setattr(world.soil, "max_grid_speed", speeds([40.0, 45.0, 50.0]))
    _, _, te, tr, info = env.step(np.zeros(4))
    assert tr and "blow-up" in info["soil_error"] and "for 3 soil steps" in info["soil_error"]
    assert world.soil.particle_count(0) == 0
    monkeypatch.setattr(world.soil, "max_grid_speed", real)
    env.reset(options={"target_y": 0.0})
    monkeypatch.setattr(world.soil, "max_grid_speed", speeds([world.BLOWUP_SPEED + 1.0]))
    _, _, te, tr, info = env.step(np.zeros(4))
    assert tr and "blow-up" in info["soil_error"] and "for 1 soil steps" in info["soil_error"]


def test_a_bucket_outside_the_soil_grid_ends_the_loading_not_the_run(env, world):
    """A policy that drives far back from the pile (10 m, seen in an evaluation) takes its bucket out of the soil
    grid: the loading ends as a failure that says so, the pile is kept, the next loading starts as usual (until
    18 Dec the solver's bounds check stopped the whole evaluation)."""
    env.reset_pile(pile_shape="convex", seed=0)
    env.reset(seed=0, options={"target_y": 0.0})
    n0 = world.soil.particle_count(0)
    lo, hi = world.soil.tool_bounds
    offset = world.vehicles[0].bucket_pose()[0][0] - CFG.start_x  # bucket ahead of the loader's reference point
    world.reset_vehicle(0, lo[0] - 1.0 - offset, 0.0, 0.0)
    assert not world.soil.tool_fits(world.vehicles[0].bucket_pose()[0])[0]
    _, _, te, tr, info = env.step(np.zeros(4))
    assert tr and not te and info["failure"] and "left the soil grid" in info["left_soil_grid"]
    assert "soil_error" not in info and world.soil.particle_count(0) == n0  # the pile is intact
    _, info = env.reset(options={"target_y": 0.0})
    assert info["loading_index"] == 1 and world.left_soil_grid[0] is None
    _, _, te, tr, info = env.step(np.zeros(4))
    assert not (te or tr)


def test_batched_envs_share_one_world(world):
    """Two envs of one world stepped together with different actions evolve as each does alone
    (the same slot stepped by itself), end their loadings on the same step and autoreset."""
    from lhd_taichi.vector import MuckingVectorEnv, RslRlVecEnv
    cfg = load_env_config("env_test", {"max_duration": 0.5})
    acts = np.array([[0.8, 0.0, 0.0, 0.3], [0.5, 0.6, -0.5, -0.4]])
    opts = {"target_y": 0.0, "pile_shape": "convex"}
    alone = []
    for i in (0, 1):  # each env alone, 0.5 s = 8 steps (the world steps only slot i)
        e = MuckingEnv(cfg, world=world, index=i, seed=11 + i)
        e.reset(seed=11 + i, options=opts)
        for _ in range(8):
            o, _, te, tr, _ = e.step(acts[i])
        assert tr
        alone.append((o["scalars"].copy(), world.vehicles[i].bucket_tip().copy()))
    venv = MuckingVectorEnv(2, cfg, world=world, seed=11)
    obs, info = venv.reset(seed=11, options=opts)
    assert obs["depth"].shape == (2, 1, 36, 64) and world.soil.particle_count(1) > 0
    for k in range(8):
        obs, r, te, tr, info = venv.step(acts)
        assert all(np.all(np.isfinite(v)) for v in obs.values())
    assert tr.all() and info["_final_obs"].all()  # 0.5 s = 8 steps: both loadings end, SAME_STEP reset
    assert np.allclose(info["final_info"]["time"], 0.5)
    fo = info["final_obs"]
    for i in (0, 1):
        assert np.allclose(fo[i]["scalars"], alone[i][0], rtol=0, atol=1e-6), f"env {i} batched differs from alone"
    # different actions, different states
    assert np.linalg.norm(alone[0][1] - alone[1][1]) > 0.05
    assert not np.allclose(fo[0]["scalars"], fo[1]["scalars"], atol=1e-3)
    rsl = RslRlVecEnv(venv)
    td = rsl.get_observations()
    assert td["policy"].shape == (2, 49)
    import torch
    td, rew, done, extras = rsl.step(torch.zeros(2, 4))
    assert rew.shape == (2,) and not done.any()


# last: it must not change the shared world's history before the tests above
def test_unrendered_parts_read_zeros_and_change_nothing_else(env):
    """`observe_only`: parts nobody reads are not rendered (zeros of their space); the dynamics, scalars, rewards
    and the soil are those of the fully rendered run to the bit. Bad keys are refused by name."""
    # the world's other slot is emptied: its soil (the batched test's) would share the substep and, creeping on while
    # these runs step, change env 0's substeps between the runs whatever is rendered
    env.world.soil.set_particles(1, np.zeros((0, 3)))

    def run(keys):
        env.observe_only(keys)
        env.reset_pile(pile_shape="left_skewed", seed=7)
        obs, _ = env.reset(seed=7, options={"target_y": 0.5})
        rng = np.random.default_rng(3)
        out = []
        for _ in range(40):
            obs, r, te, tr, info = env.step(np.array([0.8, 0.0, 0.0, 0.0]) + 0.2 * rng.uniform(-1, 1, 4))
            assert env.observation_space.contains(obs)
            out.append((obs, r, info["loaded_mass"]))
        return out, env.world.soil.export(0)["x"]
    try:
        full, x_full = run(env.observation_space.spaces)
        none, x_none = run(())
        lidar_only, _ = run(("lidar", "scalars"))
    finally:
        env.observe_only(env.observation_space.spaces)
    np.testing.assert_array_equal(x_full, x_none)
    assert any(o["depth"].any() for o, _, _ in full) and any(o["lidar"].any() for o, _, _ in full)
    for (of, rf, mf), (on, rn, mn), (ol, _, _) in zip(full, none, lidar_only):
        assert rf == rn and mf == mn and np.array_equal(of["scalars"], on["scalars"])
        assert not on["depth"].any() and not on["lidar"].any()
        assert not ol["depth"].any() and np.array_equal(ol["lidar"], of["lidar"])
    with pytest.raises(ValueError, match="not observation keys"):
        env.observe_only(["dpeth"])
    with pytest.raises(ValueError, match="'unrendered' holds"):
        load_env_config("env_test", {"unrendered": ["scalars"]})
