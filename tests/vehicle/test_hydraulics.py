"""Hydraulics: breakout force, boom raise time, articulation limits, energy account."""
import math

import numpy as np
import pytest

from lhd_common.geometry import quat_to_matrix
from vehicle.loader import Loader


def _rev_neutral(L, steps=64):
    L.set_gear(0)
    L.set_command(1.0)
    for _ in range(steps):
        L.step_physics()


def test_breakout_force_lifting_against_fixed_obstacle():
    L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 0.0, "start_bucket_deg": 0.0})
    _rev_neutral(L)
    L.anchor_rear_frame()  # measure the hydraulic force, not the machine's tipping limit
    tip = L.bucket_tip()
    # a frictionless fixed slab 0.12 m above the cutting edge, covering the front of the bucket
    ob = L.add_static_box([tip[0] + 1.0, 0.0, tip[2] + 0.12 + 1.0], [1.2, 2.5, 1.0], friction=0.0)
    L.set_command(1.0, lift=1.0)
    forces = []
    for i in range(128):
        L.step_physics()
        if i >= 96:
            forces.append(sum(c[9] for c in L.bc.getContactPoints(L.body, ob)))
    F = float(np.mean(forces))
    assert 250e3 <= F <= 400e3, f"breakout force {F / 1e3:.0f} kN, data-sheet class ~300 kN"
    # the lift cylinders are at their force limit, the boom has (nearly) stopped
    assert L.actuator_state()["cylinder_force"][0] > 0.97 * L.F_lift
    assert abs(L.qd[0]) < 0.02
    L.close()


def test_boom_raise_time_bottom_to_top():
    L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 0.0, "start_bucket_deg": 20.0})
    _rev_neutral(L)
    top = math.radians(L.cfg.chassis.boom_range_deg)
    L.set_command(1.0, lift=10.0)  # clipped to the data-sheet speed
    t = 0.0
    while L.boom_angle < top - math.radians(0.5) and t < 20:
        L.step_physics()
        t += L.dt
    assert 7.0 <= t <= 8.2, f"raise time {t:.2f} s, data sheet ~7-8 s"
    # lowering is faster
    L.set_command(1.0, lift=-10.0)
    t = 0.0
    while L.boom_angle > math.radians(0.5) and t < 20:
        L.step_physics()
        t += L.dt
    assert 3.8 <= t <= 5.2, f"lowering time {t:.2f} s, data sheet ~4-5 s"
    L.close()


def test_low_engine_speed_limits_hydraulics():
    # at idle the pump flow (speed limit) and force limit are lower: raising is slower
    L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 0.0})
    L.set_gear(0)
    L.set_command(0.0, lift=10.0)
    for _ in range(128):
        L.step_physics()
    v = L.actuator_state()["cylinder_vel"][0]
    assert 0.0 < v < 0.6 * L.cfg.hydraulics.lift.v_extend
    L.close()


def test_articulation_limits_hold(flat_loader):
    L = flat_loader
    lim = math.radians(L.cfg.chassis.articulation_limit_deg)
    _rev_neutral(L)
    for sign in (1.0, -1.0):
        L.set_command(1.0, steer=sign * 10.0)
        peak = 0.0
        for _ in range(int(8 / L.dt)):
            L.step_physics()
            peak = max(peak, sign * L.articulation_angle)
        assert sign * L.articulation_angle > lim - math.radians(1.0), "steering did not reach its stop"
        assert peak <= lim + math.radians(0.5), f"articulation {math.degrees(peak):.2f} deg past the limit"
        # at the stop the cylinder no longer moves
        assert abs(L.actuator_state()["cylinder_vel"][2]) < 1e-3


def test_bucket_and_boom_limits_hold(flat_loader):
    L = flat_loader
    _rev_neutral(L)
    ch = L.cfg.chassis
    L.set_command(1.0, lift=10.0, tilt=10.0)
    for _ in range(int(10 / L.dt)):
        L.step_physics()
    assert L.boom_angle <= math.radians(ch.boom_range_deg + 0.5)
    assert L.bucket_angle <= math.radians(ch.bucket_range_deg[1] + 0.5)
    L.set_command(1.0, lift=0.0, tilt=-10.0)
    for _ in range(int(4 / L.dt)):
        L.step_physics()
    assert L.bucket_angle >= math.radians(ch.bucket_range_deg[0] - 0.5)


def _heights(L):
    """Heights of the boom CoM, the bucket CoM and the bucket pivot in the front frame's own
    coordinates: the machine also pitches a little on its tyres as the load moves (energy from
    the tyre springs), which is not the cylinders' work."""
    ff = L.bc.getLinkState(L.body, L.j_waist, computeForwardKinematics=1)
    R, o = quat_to_matrix(ff[5]), np.array(ff[4])
    pts = [L.bc.getLinkState(L.body, L.j_boom)[0], L.bc.getLinkState(L.body, L.j_bucket)[0], L.bucket_pose()[0]]
    return [float((R.T @ (np.array(p) - o))[2]) for p in pts]


@pytest.mark.parametrize("payload", [0.0, 10000.0])
def test_lifting_costs_at_least_mgh(payload):
    L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 2.0})
    _rev_neutral(L)
    g = L.cfg.gravity
    if payload:
        L.apply_bucket_wrench([0.0, 0.0, -payload * g])  # a payload hanging on the bucket pivot
    for _ in range(32):
        L.step_physics()
    m_boom = L.bc.getDynamicsInfo(L.body, L.j_boom)[0]
    m_bucket = L.bc.getDynamicsInfo(L.body, L.j_bucket)[0]
    z0 = _heights(L)
    e0 = L.energy.lift + L.energy.tilt  # the Z-bar turns the bucket as the boom rises: tilt work
    L.set_command(1.0, lift=10.0)
    for _ in range(int(4 / L.dt)):
        L.step_physics()
    L.set_command(1.0, lift=0.0)
    for _ in range(16):
        L.step_physics()
    z1 = _heights(L)
    dE_pot = g * (m_boom * (z1[0] - z0[0]) + m_bucket * (z1[1] - z0[1]) + payload * (z1[2] - z0[2]))
    work = L.energy.lift + L.energy.tilt - e0
    assert z1[2] - z0[2] > 1.0
    assert work >= dE_pot, f"lift work {work / 1e3:.1f} kJ < potential energy gained {dE_pot / 1e3:.1f} kJ"
    assert work <= 1.25 * dE_pot, f"lift work {work / 1e3:.1f} kJ far above m g h = {dE_pot / 1e3:.1f} kJ"
    ev = L.pop_control_step()
    assert ev["lift"] == pytest.approx(L.energy.lift) and ev["lift"] > 0.8 * work
    assert ev["p_w"] == pytest.approx(ev["tilt"] + ev["lift"] + ev["steer"] + ev["engine"] / 5)
    assert ev["engine"] > 0
    L.close()


def test_force_limit_follows_engine_speed_under_load():
    """A load the lift carries at full engine speed but not at idle (force_scale 0.55 there): under
    load the achieved cylinder velocity falls short of the target."""
    def lift_rate(throttle):
        L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 5.0})
        L.anchor_rear_frame()
        L.set_gear(0)
        L.set_command(throttle)
        for _ in range(64):
            L.step_physics()
        L.apply_bucket_wrench([0.0, 0.0, -32000 * 9.81])  # 32 t on the bucket pivot
        L.set_command(throttle, lift=0.04)  # below the flow limit even at idle (0.116 x 785/2100 = 0.043)
        for _ in range(96):
            L.step_physics()
        st = L.actuator_state()
        out = (st["cylinder_vel"][0], st["cylinder_force"][0], L.F_lift * L.force_scale(L.engine_rpm), L.engine_rpm)
        L.close()
        return out
    v_full, f_full, fmax_full, rpm_full = lift_rate(1.0)
    v_idle, f_idle, fmax_idle, rpm_idle = lift_rate(0.0)
    assert rpm_full > 2000 and rpm_idle < 900
    # (the velocity motor tracks within ~2 % under this load with 30 solver iterations, ~10 % with 20)
    assert v_full > 0.95 * 0.04, "at full engine speed the lift carries 32 t"
    assert f_full < 0.8 * fmax_full  # not saturated at full engine speed
    assert v_idle < 0.5 * v_full, "at idle the force limit must hold the lift back"
    assert f_idle == pytest.approx(fmax_idle, rel=0.03)  # saturated at the idle force limit
