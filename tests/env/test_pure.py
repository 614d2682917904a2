"""Pure parts of lhd_taichi: reward terms, sensors, frame stacking, configs, the ALC's logic."""
import math

import numpy as np
import pytest

from lhd_common import ConfigError, load_drift
from lhd_taichi import rewards as R
from lhd_taichi.alc import ALC, ALCConfig, choose_edge_position
from lhd_taichi.config import EnvConfig, RewardConfig, load_env_config
from lhd_taichi.measurements import Measurements
from lhd_taichi.sensors import DepthCamera, FrameStacker, Lidar, Scene, boxes_mesh, heightmap_mesh


def test_r_p_matches_paper_formula():
    assert R.r_p(0.0) == 1.0
    assert R.r_p(4.0) == 0.0 and R.r_p(-10.0) == 0.0
    assert math.isclose(R.r_p(1.0), 1 - 0.25 ** 0.4)
    assert math.isclose(R.r_p(-1.0), R.r_p(1.0))
    with pytest.raises(ValueError, match="finite"):
        R.r_p(float("nan"))


def test_indicators_and_work():
    assert R.C(True) == 0.0 and R.C(False) == 1.0
    assert R.W(True) == 0.0 and R.W(False) == 1.0
    assert R.p_w(1.0, 2.0, 3.0, 10.0) == pytest.approx(8.0)
    assert R.r_l(0.5, 0.2) == pytest.approx(0.3)
    assert R.end_bonus(0.5, 0.8) == pytest.approx(4.0)


@pytest.mark.parametrize("energy_penalty", [True, False])
@pytest.mark.parametrize("end", [True, False])
def test_reward_is_sum_of_terms(energy_penalty, end):
    cfg = RewardConfig(energy_penalty=energy_penalty)
    work = {"tilt": 1e5, "lift": 3e5, "steer": 2e4, "engine": 5e5}
    t = R.ma_step_terms(cfg, dx=0.7, l_t=0.42, l_prev=0.40, wall_contact=False, wheel_spin=False, work=work, end_state=end)
    expect_task = 100 * 1 * 1 * (1 - (0.7 / 4) ** 0.4) * 0.02
    expect_energy = -1e-6 * (1e5 + 3e5 + 2e4 + 5e5 / 5) if energy_penalty else 0.0
    expect_bonus = 10 * (1 - (0.7 / 4) ** 0.4) * 0.42 if end else 0.0
    assert t["reward_task"] == pytest.approx(expect_task)
    assert t["reward_energy"] == pytest.approx(expect_energy)
    assert t["reward_bonus"] == pytest.approx(expect_bonus)
    assert t["reward"] == pytest.approx(t["reward_task"] + t["reward_energy"] + t["reward_bonus"])


def test_wall_contact_and_spin_zero_the_task_reward():
    cfg = RewardConfig()
    w = {"tilt": 0.0, "lift": 0.0, "steer": 0.0, "engine": 0.0}
    kw = dict(dx=0.0, l_t=0.5, l_prev=0.4, work=w, end_state=False)
    assert R.ma_step_terms(cfg, wall_contact=False, wheel_spin=False, **kw)["reward_task"] > 9.9
    assert R.ma_step_terms(cfg, wall_contact=True, wheel_spin=False, **kw)["reward_task"] == 0.0
    assert R.ma_step_terms(cfg, wall_contact=False, wheel_spin=True, **kw)["reward_task"] == 0.0


def test_mpa_reward_and_edge_spread():
    assert R.s_planarity(0.0) == 1.0
    assert R.s_planarity(math.sqrt(2)) == pytest.approx(math.exp(-1))
    assert R.mpa_reward(0.8, 0.0) == pytest.approx(0.8)
    x = np.arange(10) * 0.5 + 21.0
    h = np.zeros((10, 4))
    h[2:, 0] = 1.0; h[5:, 1] = 1.0; h[3:, 2] = 1.0; h[3:, 3] = 1.0
    assert R.pile_edge_spread(h, x) == pytest.approx(1.5)
    assert R.pile_edge_spread(h, x, y_mask=np.array([False, False, True, True])) == 0.0
    with pytest.raises(ValueError, match="nx"):
        R.pile_edge_spread(h, x[:5])


def _scene(slope=0.5):
    d = load_drift()
    v, t = d.mesh()
    xs = np.arange(21, 30.01, 0.32); ys = np.arange(-4.5, 4.51, 0.32)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    H = np.clip((X - 21) * slope, 0, 3.0)
    return Scene((v.astype(np.float32), t.astype(np.uint32)), heightmap_mesh(H, 21, -4.5, 0.32),
                 boxes_mesh([(np.array([13.0, 0, 2.0]), np.eye(3), np.array([0.5, 1.0, 1.0]))]))


def test_lidar_measures_walls_and_pile():
    cfg = EnvConfig()
    lid = Lidar(cfg.lidar)
    r = lid.scan(_scene(), base_pos=(10.0, 0.0, 0.0), base_yaw=0.0)
    assert r.shape == (5,) and r.dtype == np.float32
    # straight ahead from x = 11.2 at z = 2.9: the slope 0.5 (x - 21) reaches 2.9 at x = 26.8
    assert r[2] == pytest.approx(26.8 - 11.2, abs=0.05)
    # +-60 deg rays hit the walls at y = +-4.5: range 4.5 / sin 60
    assert r[0] == pytest.approx(4.5 / math.sin(math.radians(60)), abs=0.02)
    assert r[4] == pytest.approx(r[0], abs=1e-4)


def test_depth_camera_sees_vehicle_boxes_and_range():
    cfg = EnvConfig().mpa_camera
    cam = DepthCamera(cfg)
    img = cam.render(_scene())
    assert img.shape == (1, 44, 84) and img.dtype == np.float32
    assert 0.0 <= img.min() and img.max() <= 1.0
    # the drift camera at x = 16 looks at the pile: the centre pixel sees it closer than the face
    assert img[0, 22, 42] * cfg.max_range < 30 - 16
    on = DepthCamera(EnvConfig().ma_camera)
    a = on.render(_scene(), base_pos=(10.0, 0, 0))
    # a box right in front of the on-board camera shortens the view in the image centre
    b = on.render(Scene(*( _scene_parts())), base_pos=(10.0, 0, 0))
    assert a[0, 18, 32] < b[0, 18, 32]
    u8 = DepthCamera(cfg, dtype="uint8").render(_scene())
    assert u8.dtype == np.uint8


def _scene_parts():
    d = load_drift()
    v, t = d.mesh()
    xs = np.arange(21, 30.01, 0.32); ys = np.arange(-4.5, 4.51, 0.32)
    X, _ = np.meshgrid(xs, ys, indexing="ij")
    return (v.astype(np.float32), t.astype(np.uint32)), heightmap_mesh(np.clip((X - 21) * 0.5, 0, 3.0), 21, -4.5, 0.32)


def test_boxes_containing_camera_are_skipped():
    v, t = boxes_mesh([(np.zeros(3), np.eye(3), np.ones(3)), (np.array([5.0, 0, 0]), np.eye(3), np.ones(3))],
                      exclude_point=np.zeros(3))
    assert len(v) == 8 and len(t) == 12


def test_heightmap_mesh_rejects_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        heightmap_mesh(np.full((3, 3), np.nan), 0, 0, 0.3)
    with pytest.raises(ValueError, match="nx, ny"):
        heightmap_mesh(np.zeros(5), 0, 0, 0.3)


def test_frame_stacker_order_and_errors():
    fs = FrameStacker(4, 2)
    assert np.array_equal(fs.reset([1, 2]), [1, 2] * 4)
    fs.push([3, 4]); out = fs.push([5, 6])
    assert np.array_equal(out, [1, 2, 1, 2, 3, 4, 5, 6])
    with pytest.raises(ValueError, match="expected 2"):
        fs.push([1, 2, 3])


def test_env_config_validation():
    cfg = load_env_config("env")
    assert cfg.physics_steps_per_control == 8 and cfg.max_steps == 768
    with pytest.raises(ConfigError, match="physics_dt"):
        load_env_config("env", {"physics_dt": 0.03})
    with pytest.raises(ConfigError, match="nonsense"):
        load_env_config("env", {"nonsense": 1})
    with pytest.raises(ConfigError, match="pile shape"):
        load_env_config("env", {"pile": {"shapes": ["flat"]}})
    assert load_env_config("env_eval").evaluation is True


def _m(**kw):
    base = dict(t=0.0, lift_frac=0.0, tilt_frac=0.3, tilt_flat_frac=0.3, bucket_tip=np.array([14.0, 0.0, 0.2]))
    base.update(kw)
    return Measurements(**base)


def test_alc_state_machine():
    alc = ALC(ALCConfig(f_ref=1e5, b=1e5, f_entry=2e4, filter_hz=100.0))
    alc.reset(target_y=0.0)
    a = alc.act(_m(ground_speed=2.0))
    assert alc.state == "approach" and a[0] > 0 and abs(a[3]) < 1e-6
    # to the left of the target -> steer right (negative) on the approach
    alc2 = ALC(ALCConfig()); alc2.reset(target_y=-1.0)
    assert alc2.act(_m(ground_speed=2.0))[3] < 0
    # entry: high force, slow
    a = alc.act(_m(t=1.0, ground_speed=0.3, soil_force=np.array([3e5, 0, 0])))
    assert alc.state == "dig" and a[1] > 0 and a[2] > 0
    # slip cuts the throttle
    a_slip = alc.act(_m(t=1.1, ground_speed=0.3, wheel_slip=0.6, soil_force=np.array([3e5, 0, 0])))
    assert a_slip[0] < alc.cfg.dig_throttle
    # fully curled -> exit: full curl, no throttle
    a = alc.act(_m(t=2.0, tilt_frac=0.99, soil_force=np.array([3e5, 0, 0])))
    assert alc.state == "exit" and a[0] == 0.0 and a[2] == 1.0
    assert np.all(np.abs(a) <= 1)
    # time going backwards = a new loading
    alc.act(_m(t=0.0, ground_speed=2.0))
    assert alc.state == "approach"


def test_alc_needs_state():
    with pytest.raises(ValueError, match="bind"):
        ALC().act({"depth": np.zeros((1, 4, 4))})


def test_alc_choose_position_picks_most_exposed_edge():
    xs = 21 + 0.32 * np.arange(28)
    ys = -4.5 + 0.32 * np.arange(29)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    edge = 23.0 + 0.5 * (Y + 4.5) / 9 * 4  # edge farther out on the left (y < 0)
    h = np.where(X > edge, 2.0, 0.0)
    y = choose_edge_position(h, 21, -4.5, 0.32, y_range=2.5)
    assert y <= -2.0
    a = ALC(position_mode="edge").choose_position(heightmap=(h, 21, -4.5, 0.32))
    assert a.shape == (1,) and -1 <= a[0] <= -0.8
    assert ALC(position_mode="center").choose_position()[0] == 0.0


def test_gymnasium_ids_registered_on_light_import():
    import subprocess
    import sys
    code = ("import sys, gymnasium as gym, lhd_taichi; "
            "assert gym.spec('lhd/Mucking-v0').entry_point == 'lhd_taichi.envs:MuckingEnv'; "
            "assert gym.spec('lhd/MuckingPosition-v0').entry_point == 'lhd_taichi.envs:MuckingPositionEnv'; "
            "heavy = [m for m in ('taichi', 'pybullet', 'open3d', 'torch') if m in sys.modules]; "
            "assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)
