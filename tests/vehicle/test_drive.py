"""Drivetrain: top speed per gear, wheel spin against a wall, wall contact."""
import numpy as np
import pytest

from vehicle.loader import Loader


@pytest.mark.parametrize("gear", [1, 2, 3, 4])
def test_top_speed_per_gear_matches_data_sheet(flat_loader, gear):
    L = flat_loader
    target = L.cfg.drivetrain.top_speed_kmh[gear - 1]
    L.set_gear(gear)
    L.set_command(1.0)
    T = {1: 10.0, 2: 14.0, 3: 24.0, 4: 40.0}[gear]
    n = int(T / L.dt)
    speeds = []
    for i in range(n):
        L.step_physics()
        if i >= n - 64:
            speeds.append(L.forward_speed())
    v = 3.6 * float(np.mean(speeds))
    assert np.std(speeds) * 3.6 < 0.05 * target, "speed has not settled"
    assert abs(v - target) <= 0.10 * target, f"gear {gear}: top speed {v:.2f} km/h vs data sheet ~{target}"
    assert L.engine_rpm <= L.cfg.engine.max_rpm + 50
    assert not L.wheels_spinning()


def test_reverse_gear_drives_backwards(flat_loader):
    L = flat_loader
    L.set_gear(1)
    L.set_command(-1.0)
    for _ in range(int(6 / L.dt)):
        L.step_physics()
    v = 3.6 * L.forward_speed()
    assert v < -0.8 * L.cfg.drivetrain.top_speed_kmh[0]


def test_full_throttle_against_wall_spins_wheels():
    # start 1.5 m short of touching the face with the bucket
    L = Loader(start_pose=[22.0, 0.0, 0.0])
    L.set_gear(1)
    L.set_command(1.0)
    ev_free = None
    for k in range(12 * 16):  # 12 s of 16 Hz control steps
        L.step_physics(4)
        ev = L.pop_control_step()
        if k == 10:  # accelerating freely, before the wall
            ev_free = ev
    assert ev_free is not None and not ev_free["wheel_spin"] and not ev_free["wall_contact"]
    assert ev["wall_contact"], "the bucket should be pressed against the end wall"
    assert ev["wheel_spin"] and L.wheels_spinning()
    assert abs(L.forward_speed()) < 0.05
    assert np.max(np.abs(L.wheel_slip())) > L.cfg.sensors.slip_threshold
    L.close()


def test_driving_into_wall_sets_contact_indicator():
    L = Loader(start_pose=[21.0, 0.0, 0.0])
    assert L.wall_contact() == (False, 0.0)
    L.set_gear(1)
    L.set_command(0.6)
    touched_at = None
    for k in range(int(10 / L.dt)):
        L.step_physics()
        c, f = L.wall_contact()
        if c and f > 1e3:
            touched_at = k
            break
    assert touched_at is not None, "no wall contact after 10 s"
    tip = L.bucket_tip()
    assert tip[0] > L.drift.length - 0.3, f"contact reported with the bucket tip at x = {tip[0]:.2f}"
    assert L.pop_control_step()["wall_contact"]
    L.close()


def test_side_wall_contact_when_driving_into_it():
    L = Loader(start_pose=[8.0, 0.0, 0.3])  # yawed 17 deg towards the left wall, clear of it
    L.step_physics()
    assert not L.wall_contact()[0] and not L.pop_control_step()["wall_contact"]
    L.set_gear(1)
    L.set_command(0.5)
    hit_at = None
    for k in range(int(10 / L.dt)):
        L.step_physics()
        c, f = L.wall_contact()
        if c:
            hit_at = k * L.dt
            break
    assert hit_at is not None and hit_at > 1.0, f"contact at t = {hit_at}"
    # it is the left wall (y = +4.5) that is touched
    cps = L.bc.getContactPoints(L.body, L.walls)
    assert all(c[6][1] > L.drift.half_width - 0.2 for c in cps)
    L.close()


def test_articulated_steering_turning_radius(flat_loader):
    """Driving at a fixed articulation angle g, the front axle centre circles with the kinematic
    radius of an articulated machine with the waist midway: R = (a + b cos g) / sin g."""
    import math
    L = flat_loader
    L.set_gear(1)
    L.set_command(0.0, steer=1.0)
    for _ in range(int(5 / L.dt)):
        L.step_physics()
    L.set_command(0.6, steer=0.0)
    pts = []
    for k in range(int(30 / L.dt)):
        L.step_physics()
        if k % 16 == 0 and k * L.dt > 8:
            ls = L.bc.getLinkStates(L.body, L.j_wheels[:2])
            pts.append(0.5 * (np.array(ls[0][0]) + np.array(ls[1][0]))[:2])
    pts = np.array(pts)
    A = np.c_[2 * pts, np.ones(len(pts))]
    c = np.linalg.lstsq(A, (pts ** 2).sum(1), rcond=None)[0]
    R = math.sqrt(c[2] + c[0] ** 2 + c[1] ** 2)
    g = abs(L.articulation_angle)
    a = b = 0.5 * L.cfg.chassis.wheelbase
    assert g > math.radians(30)
    assert R == pytest.approx((a + b * math.cos(g)) / math.sin(g), rel=0.05)
