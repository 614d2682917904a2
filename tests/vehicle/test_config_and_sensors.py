"""Config validation, determinism, structure, sensors and the soil-coupling port."""
import math

import numpy as np
import pytest

from lhd_common.config import ConfigError
from lhd_common.geometry import ToolGeometry, quat_to_matrix
from vehicle.config import load_vehicle_config
from vehicle.loader import Loader


def test_config_file_loads_and_matches_paper():
    c = load_vehicle_config()
    assert c.mass.total == 50000.0 and c.bucket.width == 3.5
    assert len(c.drivetrain.gears) == 4


@pytest.mark.parametrize("override, key", [
    ({"mass": {"bucket": -10.0}}, "mass.bucket"),
    ({"drivetrain": {"gears": []}}, "drivetrain.gears"),
    ({"drivetrain": {"gearz": [1.0]}}, "gearz"),
    ({"wheelbase": 4.0}, "wheelbase"),
    ({"dt": 0.05}, "dt"),
    ({"tyre": {"stiffness": "soft"}}, "stiffness"),
    ({"engine": {"torque": [1.0, 2.0]}}, "engine.torque"),
])
def test_bad_parameters_raise_a_clear_error(override, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_vehicle_config(overrides=override)
    with pytest.raises(ConfigError):
        Loader(overrides=override)


def test_bad_commands_raise():
    L = Loader(world="flat")
    with pytest.raises(ValueError, match="finite"):
        L.set_command(float("nan"))
    with pytest.raises(ValueError, match="gear"):
        L.set_gear(7)
    L.close()


def _run(seed):
    L = Loader(overrides={"start_noise": [0.5, 0.5, 0.05]}, seed=seed)
    rng = np.random.default_rng(123)
    for _ in range(60):
        a = rng.uniform(-1, 1, 4)
        L.set_command(a[0], 0.1 * a[1], 0.3 * a[2], 0.2 * a[3])
        L.step_physics(4)
        L.pop_control_step()
    s = L.state_vector()
    L.close()
    return s


def test_same_seed_gives_identical_trajectory():
    a, b = _run(7), _run(7)
    assert np.array_equal(a, b)
    c = _run(8)
    assert not np.array_equal(a, c)


def test_reset_reproduces_the_fresh_trajectory():
    L = Loader(world="flat")
    def go():
        for _ in range(40):
            L.set_command(0.7, 0.05, 0.1, 0.05)
            L.step_physics(4)
        return L.state_vector()
    a = go()
    L.reset()
    b = go()
    assert np.array_equal(a, b)
    L.close()


def test_structure_and_mass():
    L = Loader(world="flat")
    s = L.structure()
    assert s["bodies"] == 13 and s["joints"] == 12 and s["prismatic"] == 4
    assert s["mass_kg"] == pytest.approx(50000.0)
    assert 8.0 <= s["bucket_volume_m3"] <= 9.2
    # static axle loads match the configured split (averaged over 1 s after settling)
    L.set_gear(0)
    for _ in range(128):
        L.step_physics()
    loads = np.zeros(4)
    for _ in range(64):
        L.step_physics()
        loads += L.wheel_loads() / 64
    assert loads.sum() == pytest.approx(50000 * 9.81, rel=0.03)
    assert loads[:2].sum() / loads.sum() == pytest.approx(L.cfg.mass.front_axle_load_fraction, abs=0.03)
    L.close()


def test_lidar_measures_walls_and_never_the_vehicle():
    L = Loader(start_pose=[10.0, 0.0, 0.0])
    L.set_gear(0)
    for _ in range(32):
        L.step_physics()
    o, d = L.lidar_rays()
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    dist = L.lidar()
    hw = L.drift.half_width
    ang = np.radians(L.cfg.sensors.lidar_angles_deg)
    for a, r, oo in zip(ang, dist, o):
        if abs(a) > 0.1:
            assert r == pytest.approx((hw - np.sign(a) * oo[1]) / abs(math.sin(a)), abs=0.05)
    ahead = dist[np.argmin(np.abs(ang))]
    assert ahead == pytest.approx(L.drift.length - o[0][0], abs=0.05)
    # raise the boom: the bucket passes through the sensor's rays; they still see the walls/face
    L.set_command(1.0, lift=10.0)
    crossed = False
    for _ in range(int(4 / L.dt)):
        L.step_physics()
        o2, d2 = L.lidar_rays()
        blocked = L.bc.rayTestBatch([list(x) for x in o2], [list(x + 40 * y) for x, y in zip(o2, d2)])
        crossed |= any(h[0] == L.body for h in blocked)  # an unfiltered ray would hit the bucket
        assert np.allclose(L.lidar(), dist, atol=0.15)
    assert crossed, "the bucket never crossed a ray: the test does not test the filter"
    L.close()


def test_bucket_port_pose_velocity_geometry_and_wrench():
    L = Loader(world="flat")
    L.set_gear(0)
    for _ in range(32):
        L.step_physics()
    geo = L.bucket_geometry()
    assert isinstance(geo, ToolGeometry) and len(geo.parts) == 5 and geo.hull_points.shape == (8, 3)
    pos, quat = L.bucket_pose()
    assert pos[0] == pytest.approx(L.start_pose[0] + L.cfg.chassis.bucket_pivot[0], abs=0.3)
    # the cutting edge lies at the bucket's front, near the floor
    tip = L.bucket_tip()
    assert tip[0] > pos[0] + 2.0 and tip[2] < pos[2] + 0.3
    # velocity of the pivot: raising the boom moves it up
    L.set_command(1.0, lift=10.0)
    for _ in range(16):
        L.step_physics()
    v, w = L.bucket_velocity()
    p0 = L.bucket_pose()[0]
    L.step_physics()
    p1 = L.bucket_pose()[0]
    assert np.allclose(v, (p1 - p0) / L.dt, atol=0.03)
    assert v[2] > 0.1
    # a downward wrench slows the lift, an upward one speeds it (the same force limit)
    L.set_command(1.0, lift=0.0)
    for _ in range(16):
        L.step_physics()
    tau0 = L.actuator_state()["cylinder_force"][0]
    L.apply_bucket_wrench([0, 0, -100e3])
    for _ in range(32):
        L.step_physics()
    tau1 = L.actuator_state()["cylinder_force"][0]
    assert tau1 > tau0 + 100e3  # the cylinders carry the extra load
    L.clear_bucket_wrench()
    L.close()


def test_vehicle_boxes_and_fractions():
    L = Loader(start_pose=[10.0, 0.0, 0.0])
    L.set_gear(0)
    for _ in range(32):
        L.step_physics()
    boxes = L.vehicle_boxes()
    assert len(boxes) == 13
    lo = min(c[0] - np.abs(R).dot(h)[0] for c, R, h in boxes)
    hi = max(c[0] + np.abs(R).dot(h)[0] for c, R, h in boxes)
    assert 10.8 <= hi - lo <= 11.8  # overall length ~11.3 m (data sheet)
    width = max(c[1] + np.abs(R).dot(h)[1] for c, R, h in boxes) - min(c[1] - np.abs(R).dot(h)[1] for c, R, h in boxes)
    assert 2.9 <= width <= 3.6  # tyres 3.0 m, bucket 3.5 m
    assert 0.0 <= L.lift_fraction() <= 0.2 and 0.0 <= L.tilt_fraction() <= 1.0
    # the bucket floor is level when tilt_fraction == tilt_flat_fraction
    assert abs(L.tilt_fraction() - L.tilt_flat_fraction()) < 0.15
    assert abs(L.front_yaw()) < 0.01
    # the boxes from the one getLinkStates query are the links' own states, box by box (after the machine moved)
    import pybullet as p
    L.set_command(0.6, 0.5, -0.3, 0.5)
    for _ in range(40):
        L.step_physics()
    link_ids = {"rear_frame": -1, **L.link}
    ref = []
    for name, c, rpy, size in L.mass_layout.boxes:
        if link_ids[name] == -1:
            pos, orn = L.base_pose()
        else:
            st = L.bc.getLinkState(L.body, link_ids[name], computeForwardKinematics=1)
            pos, orn = np.array(st[4]), st[5]
        R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        ref.append((pos + R @ np.array(c, float), R @ np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3)))
    for j in L.j_wheels:
        st = L.bc.getLinkState(L.body, j, computeForwardKinematics=1)
        ref.append((np.array(st[4]), np.array(p.getMatrixFromQuaternion(st[5])).reshape(3, 3)))
    got = L.vehicle_boxes()
    assert len(got) == len(ref)
    for (c, R, _), (c_ref, R_ref) in zip(got, ref):
        assert np.array_equal(c, c_ref) and np.array_equal(R, R_ref)
    L.close()


def test_linkage_that_cannot_close_is_a_config_error():
    with pytest.raises(ConfigError, match="Z-bar"):
        Loader(overrides={"chassis": {"bucket_range_deg": [-80.0, 45.0]}})
