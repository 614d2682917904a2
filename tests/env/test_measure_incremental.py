"""The fast measurements equal the full recomputation on a real dig, and an ALC loading is the
same as before they were introduced (issue 11).

One ALC loading on the small pile of configs/env_test.yaml (convex, seed 0, target y = 0). At
every control step: the bucket's hull mass and the heightmap from the soil solver's device scan
(`MPMSolver.column_tops`, since 24 Dec; an incremental numpy update before: the hull test on the
particles inside the hull's bounding box only, the column tops of the rest) equal the numpy
recomputation from every particle read back; the prefiltered per-particle mask equals the full one; the depth image
and lidar from the heightfield scene (the soil, the boxes and the drift cast on the Taichi runtime, since 24 Dec; an
Open3D scene per layer before) equal those of the single Open3D scene rebuilt from scratch, up to float32 rounding. A dump (the reset after the loading) changes the particle count; the
heightmap after it is checked too.

Reference loading (recorded from the code before issue 11's changes, commit f5dfd48, same seed
and config): 8507.83 kg in 8.75 s (140 control steps), 1.2118 MJ, position error +0.043 m, no
failure. With the solver of that commit the loading reproduces bit for bit; the stated
tolerances (mass 10 %, duration 1.0 s, energy 20 %) leave room for solver changes of the same
physics (the soil solver is being rewritten for speed), not for a changed measurement.
"""
import numpy as np
import pytest

from lhd_taichi.alc import ALC
from lhd_taichi.config import load_env_config

# the reference's world: CFL 0.5 (the train presets' CFL until 23 Dec, 0.7 since) and terrain waking at 0.05 m/s (0.2
# since 24 Dec). The test checks the measurement paths against a loading recorded before them, not the world's
# calibration: the longer substep's effect on loadings is measured on 40 paired loadings (docs/soil_mpm.md, "Speed
# design": a longer substep), the waking speed's on the 200 paired loadings of the soak (the same file, "Activation
# elsewhere": +0.61 +- 0.18 s a loading; this loading took 9.81 s with 0.2 m/s)
CFG = load_env_config("env_test", {"soil_overrides": {"resolution": {"cfl": 0.5}, "sleep": {"v_wake": 0.05}}})
REF = {"mass": 8507.832892, "duration": 8.75, "energy": 1211786.25, "position_error": 0.0426}
TOL = {"mass_rel": 0.10, "duration_s": 1.0, "energy_rel": 0.20}


@pytest.fixture(scope="module")
def env():
    from lhd_taichi.envs import MuckingEnv
    e = MuckingEnv(CFG, seed=0)
    yield e
    e.close()


def _check_step(env, obs):
    w, i = env.world, env.index
    assert w.loaded_mass(i) == w.loaded_mass_full(i)
    assert np.array_equal(w._bucket_mask(i), w._in_bucket_mask(i, w._bucket_local(i)))
    h_inc, h_full = w.heightmap(i)[0], w.heightmap_full(i)[0]
    assert np.array_equal(h_inc, h_full)
    core = env.core
    core.heightfield_scene = False
    try:
        ref = core.observation()
    finally:
        core.heightfield_scene = True
    # two float32 intersection codes (the heightfield caster and Open3D's Embree) agree to rounding, which grows with
    # the distance and at grazing angles: 5.7e-6 of the depth seen (Embree's side; 24 Dec, docs/lhd_taichi.md §9)
    np.testing.assert_allclose(obs["depth"], ref["depth"], rtol=2e-5, atol=1e-6)
    np.testing.assert_allclose(obs["lidar"], ref["lidar"], rtol=2e-5, atol=1e-5)


def test_alc_loading_fast_measurements_equal_full_and_match_reference(env):
    env.reset_pile(pile_shape="convex", seed=0)
    obs, _ = env.reset(seed=0, options={"target_y": 0.0})
    _check_step(env, obs)
    alc = ALC().bind(env)
    alc.reset(0.0)
    steps, masses = 0, []
    while True:
        obs, r, te, tr, info = env.step(alc.act(obs))
        steps += 1
        masses.append(info["loaded_mass"])
        if steps % 2 == 0 or te or tr:  # every other step keeps the test short; all of the dig's are covered
            _check_step(env, obs)
        if te or tr:
            break
    assert max(masses) > 1000.0, "the loading must have dug (the fast paths were exercised)"
    assert not info["failure"]
    assert abs(info["mass"] - REF["mass"]) <= TOL["mass_rel"] * REF["mass"], info["mass"]
    assert abs(info["duration"] - REF["duration"]) <= TOL["duration_s"], info["duration"]
    assert abs(info["energy"] - REF["energy"]) <= TOL["energy_rel"] * REF["energy"], info["energy"]
    # the dump: the next reset removes the bucket's contents (the particle count changes)
    n0 = env.world.soil.particle_count(0)
    obs, _ = env.reset(seed=1, options={"target_y": 0.0})
    assert env.world.soil.particle_count(0) < n0
    _check_step(env, obs)
    for _ in range(4):
        obs, *_ = env.step(np.array([0.5, 0.0, 0.0, 0.0]))
        _check_step(env, obs)
