"""ProcessVectorEnv (one spawned worker per env, one Taichi thread each) on the small test pile:
Gymnasium's vector contract with SAME_STEP autoreset, the same trajectories from the same seeds
in both workers, and the rsl-rl adapter over it. Two workers compile the solver once each
(offline cache), so this module costs about a minute on an idle 2-core machine."""
import numpy as np
import pytest

from lhd_taichi.config import load_env_config

CFG = load_env_config("env_test", {"max_duration": 1.0})  # 16 control steps: a loading ends within the test


def test_process_vector_env_plumbing_on_the_test_double():
    """The worker plumbing in seconds: spawned workers each with a FakeWorld (no soil, no PyBullet)."""
    import functools
    from fake_world import FakeWorld
    from lhd_taichi.async_vector import ProcessVectorEnv
    from lhd_taichi.vector import RslRlVecEnv
    cfg = load_env_config("env_test", {"max_duration": 0.5})
    v = ProcessVectorEnv(2, cfg, seed=0, world_factory=functools.partial(FakeWorld, n_envs=1))
    try:
        obs, _ = v.reset(seed=[1, 1], options={"target_y": 0.0})
        assert v.observation_space.contains(obs)
        for _ in range(cfg.max_steps):
            obs, rew, term, trunc, info = v.step(np.tile([0.5, 0.0, 0.0, 0.0], (2, 1)))
            assert np.array_equal(obs["scalars"][0], obs["scalars"][1]) and rew[0] == rew[1]
        assert trunc.all() and info["_final_obs"].all() and set(info["final_obs"][0]) == {"depth", "lidar", "scalars"}
        assert [m.t for m in v.call("measurements")] == [0.0, 0.0]  # SAME_STEP: already reset
        # the workers time each step while profiling (the bench's wait for the slowest worker), an autoreset included
        v.call("profile", True)
        for _ in range(cfg.max_steps + 2):
            v.step(np.tile([0.5, 0.0, 0.0, 0.0], (2, 1)))
        v.call("profile", False, False)
        times = np.array(v.call("step_times"))
        assert times.shape == (2, cfg.max_steps + 2) and np.all(times > 0)
        v.step(np.tile([0.5, 0.0, 0.0, 0.0], (2, 1)))  # not profiled: not kept
        assert np.array_equal(np.array(v.call("step_times")), times)
        # one worker a CPU where there is one for each (LHD_PIN_WORKERS, default 1), else as the parent
        import os
        from lhd_taichi.async_vector import pin_workers_enabled
        cpus = sorted(os.sched_getaffinity(0))
        want = [[cpus[0]], [cpus[1 % len(cpus)]]] if pin_workers_enabled(2) else [cpus, cpus]
        assert list(v.call("cpu_affinity")) == want
        rsl = RslRlVecEnv(v)
        td = rsl.get_observations()
        assert td["depth"].shape[0] == 2
        with pytest.raises(ValueError):
            v.step(np.zeros((3, 4)))
    finally:
        v.close()


def test_worker_step_split_is_the_slowest_worker_beyond_the_mean():
    from lhd_taichi.bench import _worker_step_split
    times = np.array([[0.010, 0.030], [0.020, 0.010]])  # 2 workers x 2 steps (s): slowest 20 and 30 ms
    sp = _worker_step_split(times, step_ms=30.0, policy_ms=1.0)
    assert sp["mean"] == pytest.approx(17.5) and sp["slowest"] == pytest.approx(25.0)
    assert sp["wait_for_slowest"] == pytest.approx(7.5) and sp["ipc_and_parent"] == pytest.approx(4.0)
    assert _worker_step_split(np.zeros((0,)), 1.0, 0.0) == {}


@pytest.fixture(scope="module")
def venv():
    from lhd_taichi.async_vector import ProcessVectorEnv
    v = ProcessVectorEnv(2, CFG, seed=0)
    yield v
    v.close()


def test_process_vector_env_same_step_autoreset_and_seeds(venv):
    from lhd_taichi.measurements import Measurements
    assert venv.metadata["autoreset_mode"].name == "SAME_STEP"
    venv.call("reset_pile", pile_shape="convex", seed=3)
    obs, info = venv.reset(seed=[5, 5], options={"target_y": 0.0})
    assert venv.observation_space.contains(obs)
    rng = np.random.default_rng(0)
    ended = False
    for k in range(CFG.max_steps + 1):
        a = np.array([0.6, 0.1, 0.0, 0.0]) + 0.1 * rng.uniform(-1, 1, 4)
        obs, rew, term, trunc, info = venv.step(np.stack([a, a]))
        assert obs["depth"].shape == (2,) + venv.single_observation_space["depth"].shape
        # same seed, same actions, one world per process: the two workers run the same loading
        assert np.array_equal(obs["depth"][0], obs["depth"][1]) and np.array_equal(obs["scalars"][0], obs["scalars"][1])
        assert rew[0] == rew[1]
        if trunc.any() or term.any():
            ended = True
            assert info["_final_obs"].all()
            assert set(info["final_obs"][0]) == {"depth", "lidar", "scalars"}
            assert info["final_info"]["failure"].shape == (2,)
            break
    assert ended, "the 1 s loadings must end (truncated) within max_steps + 1 steps"
    ms = venv.call("measurements")
    assert len(ms) == 2 and all(isinstance(m, Measurements) for m in ms)
    assert ms[0].t == 0.0  # SAME_STEP: the workers are already at the next loading's start


def test_rsl_rl_adapter_over_process_env(venv):
    import torch
    from lhd_taichi.vector import RslRlVecEnv
    rsl = RslRlVecEnv(venv)
    td = rsl.get_observations()
    assert td["depth"].shape[0] == 2 and td["policy"].shape == (2, td["lidar"].shape[1] + td["scalars"].shape[1])
    for _ in range(CFG.max_steps + 1):
        td, rew, done, extras = rsl.step(torch.zeros(2, 4))
        assert rew.shape == (2,) and "time_outs" in extras
        if done.any():
            assert "final_observations" in extras and "/loading/mass" in extras["log"]
            break
    else:
        pytest.fail("no loading ended")


def test_worker_pinning_follows_its_setting(monkeypatch):
    """Workers are pinned only with one for each allowed CPU and LHD_PIN_WORKERS not 0; a bad value is named."""
    import os
    from lhd_taichi.async_vector import pin_workers_enabled
    n = len(os.sched_getaffinity(0))
    monkeypatch.setenv("LHD_PIN_WORKERS", "1")
    assert pin_workers_enabled(n) and not pin_workers_enabled(n + 1)
    monkeypatch.setenv("LHD_PIN_WORKERS", "0")
    assert not pin_workers_enabled(n)
    monkeypatch.setenv("LHD_PIN_WORKERS", "yes")
    with pytest.raises(ValueError, match="LHD_PIN_WORKERS must be 0 or 1"):
        pin_workers_enabled(n)
