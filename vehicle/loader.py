"""`Loader`: the ScoopTram ST18 in its own PyBullet world (drift or flat floor).

Control: `set_command(throttle, lift, tilt, steer)` then `step_physics(n)`, or `step(...)`.

* throttle in [-1, 1]: |throttle| is the accelerator pedal; its sign picks the direction
  (> 0 forward gear, < 0 reverse gear, both of index `gear`); at exactly 0 the last direction
  is kept (a torque-converter machine then creeps at idle). `set_gear(0)` is neutral.
* lift, tilt, steer: target cylinder velocities in m/s (lift: + raises the boom; tilt: + extends
  the tilt cylinder = curls the bucket back; steer: + extends the equivalent steering cylinder
  = turns left). They are clipped to the data-sheet speeds scaled by pump flow (engine speed).
  The hydraulic force limit (relief pressure x piston area x force_scale(engine rpm)) may keep
  the achieved velocity below the target.

All vectors are in the world frame (z up, x along the drift) unless named otherwise.
"""
from __future__ import annotations

import contextlib
import functools
import math
import os
import shutil
import sys
import weakref
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
from pybullet_utils import bullet_client

from lhd_common.config import ConfigError
from lhd_common.drift import DriftGeometry, load_drift
from lhd_common.geometry import ToolGeometry, quat_to_matrix
from .config import VehicleConfig, load_vehicle_config
from .drivetrain import RPM, Drivetrain, Table
from .kinematics import LiftKinematics, SteerKinematics, ZBarKinematics
from .model import HUBS, LINKS, WHEELS, bucket_tool_geometry, bucket_volume, write_urdf
from .world import build_floor, build_walls

GROUPS = ("tilt", "lift", "steer", "engine")
VEHICLE_GROUP = 4            # collision filter group of every vehicle link (static bodies: 2, dynamic: 1)
RAY_MASK = 0xFFFF & ~VEHICLE_GROUP  # lidar rays see everything but the vehicle


@contextlib.contextmanager
def _quiet_stdout():
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


@dataclass
class Energy:
    """Work (J) per group; hydraulic work counts |F v| (no regeneration when a load lowers)."""
    tilt: float = 0.0
    lift: float = 0.0
    steer: float = 0.0
    engine: float = 0.0

    def p_w(self) -> float:
        """The paper's p_w = p_tilt + p_lift + p_steer + p_engine / 5."""
        return self.tilt + self.lift + self.steer + self.engine / 5.0

    def as_dict(self) -> dict:
        return {"tilt": self.tilt, "lift": self.lift, "steer": self.steer, "engine": self.engine, "p_w": self.p_w()}


class _Owned:
    """What a Loader must release: its physics client and its temporary URDF folders. Released
    by `Loader.close`, when the Loader is collected, or, for one left unclosed, at interpreter exit
    (a `weakref.finalize` hook runs at exit before the modules are torn down, so pybullet's own
    `BulletClient.__del__` later finds the client disconnected and does nothing)."""

    __slots__ = ("bc", "dirs")

    def __init__(self):
        self.bc = None
        self.dirs: list[str] = []

    def release(self) -> None:
        bc, self.bc = self.bc, None
        if bc is not None:
            try:
                bc.disconnect()
            except Exception:
                pass
        while self.dirs:
            shutil.rmtree(self.dirs.pop(), ignore_errors=True)


class Loader:
    """The loader and its world. One `BulletClient(DIRECT)` per instance (never the global one).

    Parameters
    ----------
    config: VehicleConfig, a YAML path/name or a mapping (merged over configs/vehicle_st18.yaml).
    world: "drift" (floor, walls, roof and end wall from configs/drift.yaml) or "flat" (floor only).
    drift: a DriftGeometry to use instead of configs/drift.yaml.
    overrides: mapping merged over the config (e.g. {"dt": 0.02}).
    seed: seed of the start-pose noise (`start_noise`), see `reset`.
    """

    def __init__(self, config=None, world: str = "drift", drift: DriftGeometry | None = None,
                 overrides=None, seed: int | None = None, start_pose=None):
        if isinstance(config, VehicleConfig) and overrides is None:
            self.cfg = config
        elif isinstance(config, VehicleConfig):
            raise ValueError("pass overrides with a config file or mapping, not with a VehicleConfig instance")
        else:
            self.cfg = load_vehicle_config(config if config is not None else "vehicle_st18.yaml", overrides)
        if world not in ("drift", "flat"):
            raise ValueError(f"world must be 'drift' or 'flat', got {world!r}")
        self.world = world
        self.drift = drift if drift is not None else load_drift()
        cfg = self.cfg
        self.dt = cfg.dt
        self._owned = _Owned()
        self._finalizer = weakref.finalize(self, self._owned.release)  # holds no reference to self
        self.urdf_path, self.mass_layout = write_urdf(cfg)
        self._owned.dirs.append(os.path.dirname(self.urdf_path))
        self.tool = bucket_tool_geometry(cfg)
        self.bucket_volume = bucket_volume(cfg)
        h, ch = cfg.hydraulics, cfg.chassis
        E = (ch.bucket_pivot[0] - ch.boom_pivot[0], ch.bucket_pivot[1] - ch.boom_pivot[1])
        self.lift_kin = LiftKinematics(h.lift_frame_pin, h.lift_boom_pin)
        self.zbar = ZBarKinematics(h.tilt_frame_pin, h.zbar_crank_pivot, h.zbar_crank_lower, h.zbar_crank_upper,
                                   h.zbar_lower_dir, E, cfg.bucket.link_pin)
        self.steer_kin = SteerKinematics(h.steer_rear_pin, h.steer_front_pin)
        for th in np.linspace(math.radians(ch.bucket_range_deg[0]), math.radians(ch.bucket_range_deg[1]), 33):
            if self.zbar.crank_F(float(th)) is None:
                raise ConfigError(f"Z-bar cannot close at bucket angle {math.degrees(th):.1f} deg: "
                                  "check 'hydraulics.zbar_*' and 'chassis.bucket_range_deg'")
        self._th_lo, self._th_hi = (math.radians(v) for v in ch.bucket_range_deg)
        self.force_scale = Table(h.force_scale_rpm, h.force_scale)
        self.flow_scale = Table(h.flow_scale_rpm, h.flow_scale)
        self.F_lift = h.lift.count * h.relief_pressure * h.lift.area
        self.F_tilt = h.tilt.count * h.relief_pressure * h.tilt.area
        self.F_steer = h.steer.count * h.relief_pressure * h.steer.area
        self.drivetrain = Drivetrain(cfg)
        with _quiet_stdout():  # the C library prints "argv[0]=" on connect; keep stdout for JSON
            self.bc = bullet_client.BulletClient(connection_mode=p.DIRECT)
        self._owned.bc = self.bc
        cid = self.bc._client
        # bound raw functions: BulletClient's __getattr__ builds a partial on every call
        self._p_step = functools.partial(p.stepSimulation, physicsClientId=cid)
        self._p_states = functools.partial(p.getJointStates, physicsClientId=cid)
        self._p_motors = functools.partial(p.setJointMotorControlArray, physicsClientId=cid)
        self._p_link = functools.partial(p.getLinkState, physicsClientId=cid)
        self._p_links = functools.partial(p.getLinkStates, physicsClientId=cid)
        self._p_contacts = functools.partial(p.getContactPoints, physicsClientId=cid)
        self._p_ext_torque = functools.partial(p.applyExternalTorque, physicsClientId=cid)
        self._start_pose_override = None if start_pose is None else [float(v) for v in start_pose]
        self.reset(seed=seed)

    # ------------------------------------------------------------------ building / reset
    def reset(self, seed: int | None = None, start_pose=None) -> None:
        """Rebuild the world from scratch (bit-reproducible) and place the machine.

        start_pose = (x, y, yaw) of the waist joint's ground point (default: config `start_pose`);
        with a seed, uniform noise of +-`start_noise` is added to it (numpy Generator(seed))."""
        cfg, bc = self.cfg, self.bc
        bc.resetSimulation()
        bc.setGravity(0, 0, -cfg.gravity)
        bc.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSolverIterations=cfg.solver_iterations,
                                     numSubSteps=0, deterministicOverlappingPairs=1)
        self.floor = build_floor(bc, self.drift)
        self.walls = build_walls(bc, self.drift) if self.world == "drift" else None
        pose = list(start_pose if start_pose is not None else
                    (self._start_pose_override or cfg.start_pose))
        if len(pose) != 3:
            raise ValueError(f"start_pose needs (x, y, yaw), got {pose}")
        if seed is not None:
            rng = np.random.default_rng(seed)
            pose = [float(v + rng.uniform(-n, n)) for v, n in zip(pose, cfg.start_noise)]
        self.start_pose = pose
        x, y, yaw = pose
        fa = cfg.mass.front_axle_load_fraction
        sag = 0.5 * cfg.mass.total * cfg.gravity / (2 * cfg.tyre.stiffness)
        z = cfg.chassis.waist_height - sag + 0.005  # tyres settle onto the floor
        if not self.urdf_path or not os.path.exists(self.urdf_path):  # removed (close, tmp cleaning)
            self.urdf_path, self.mass_layout = write_urdf(self.cfg)
            self._owned.dirs.append(os.path.dirname(self.urdf_path))
        self.body = bc.loadURDF(self.urdf_path, [x, y, z], bc.getQuaternionFromEuler([0, 0, yaw]),
                                flags=bc.URDF_USE_INERTIA_FROM_FILE)
        names = {bc.getJointInfo(self.body, j)[12].decode(): j for j in range(bc.getNumJoints(self.body))}
        self.link = {n: names[n] for n in LINKS}
        self.j_waist = self.link["front_frame"]
        self.j_boom = self.link["boom"]
        self.j_bucket = self.link["bucket"]
        self.j_osc = self.link["rear_axle"]
        self.j_wheels = [self.link[n] for n in WHEELS]
        self.j_hyd = [self.j_boom, self.j_bucket, self.j_waist]
        self.j_tyres = [self.link[n] for n in HUBS]
        self.j_all = self.j_hyd + self.j_wheels + [self.j_osc] + self.j_tyres
        self.j_torque = self.j_wheels + self.j_tyres
        nj = bc.getNumJoints(self.body)
        bc.resetJointState(self.body, self.j_boom, math.radians(cfg.start_boom_deg))
        bc.resetJointState(self.body, self.j_bucket, math.radians(cfg.start_bucket_deg))
        # default velocity motors off everywhere (wheels then take TORQUE_CONTROL)
        bc.setJointMotorControlArray(self.body, list(range(nj)), bc.VELOCITY_CONTROL, targetVelocities=[0.0] * nj,
                                     forces=[0.0] * nj)
        for j in range(-1, nj):
            bc.setCollisionFilterGroupMask(self.body, j, VEHICLE_GROUP, 0xFFFF)
            bc.changeDynamics(self.body, j, linearDamping=0.0, angularDamping=0.0, lateralFriction=0.6,
                              restitution=0.0)
        t = cfg.tyre
        for j in self.j_wheels:
            bc.changeDynamics(self.body, j, lateralFriction=t.friction, rollingFriction=0.0, spinningFriction=0.0,
)
        # static tyre deflection from the axle loads (so that the machine starts near equilibrium)
        W = self.mass_layout.total_mass * cfg.gravity
        fa = cfg.mass.front_axle_load_fraction
        self._tyre_preload = [0.5 * fa * W / t.stiffness] * 2 + [0.5 * (1 - fa) * W / t.stiffness] * 2
        for j, d0 in zip(self.j_tyres, self._tyre_preload):
            bc.resetJointState(self.body, j, d0)
        # joint limits (stroke ends, articulation stops) must hold against the full cylinder force
        for j in self.j_hyd + [self.j_osc] + self.j_tyres:
            bc.changeDynamics(self.body, j, jointLimitForce=1.0e9)
        self._limits = [bc.getJointInfo(self.body, j)[8:10] for j in self.j_hyd]
        # the passive rear-axle oscillation gets a little damping
        bc.changeDynamics(self.body, self.j_osc, jointDamping=2.0e4)
        self.drivetrain.reset()
        self.gear = 1            # requested gear (0 = neutral)
        self.engaged_gear = 1    # the gear actually in (see the shift inhibitor in step_physics)
        self.direction = 1
        self.cmd = (0.0, 0.0, 0.0, 0.0)
        self._wrench = None
        self.energy = Energy()
        self._energy_mark = Energy()
        self.time = 0.0
        self.steps = 0
        self._hyd_force = [0.0, 0.0, 0.0]   # cylinder-group forces (lift, tilt, steer), N
        self._hyd_vel = [0.0, 0.0, 0.0]     # cylinder velocities, m/s
        self._wheel_torque = [0.0] * 4
        self._spin_since_mark = False
        self._contact_since_mark = False
        self._max_wall_force_since_mark = 0.0
        self._read_joints()
        self._update_kinematics()
        self._J_wheels = sum(bc.getDynamicsInfo(self.body, j)[2][1] for j in self.j_wheels)
        self._base_inertial_offset = np.array(bc.getDynamicsInfo(self.body, -1)[3])

    # ------------------------------------------------------------------ commands
    def set_gear(self, gear: int) -> None:
        """0 = neutral, 1..N = gear index (forward or reverse by the throttle's sign)."""
        n = max(len(self.cfg.drivetrain.gears), len(self.cfg.drivetrain.reverse_gears))
        if not (isinstance(gear, (int, np.integer)) and 0 <= gear <= n):
            raise ValueError(f"gear must be an int in [0, {n}], got {gear!r}")
        self.gear = int(gear)

    def set_command(self, throttle: float = 0.0, lift: float = 0.0, tilt: float = 0.0, steer: float = 0.0) -> None:
        vals = [float(throttle), float(lift), float(tilt), float(steer)]
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"commands must be finite, got {vals}")
        vals[0] = min(max(vals[0], -1.0), 1.0)
        if vals[0] > 0:
            self.direction = 1
        elif vals[0] < 0:
            self.direction = -1
        self.cmd = tuple(vals)

    def apply_bucket_wrench(self, force_world, torque_world=(0.0, 0.0, 0.0)) -> None:
        """External force (N) and torque (N m), world frame, on the bucket link, applied at/about
        the bucket link frame origin (the boom-bucket pivot axis centre, `bucket_pose()[0]`).
        Re-applied every physics step until replaced; `clear_bucket_wrench()` removes it."""
        f = [float(v) for v in force_world]
        t = [float(v) for v in torque_world]
        if len(f) != 3 or len(t) != 3 or not all(map(math.isfinite, f + t)):
            raise ValueError("bucket wrench needs finite 3-vectors")
        self._wrench = (f, t)

    def clear_bucket_wrench(self) -> None:
        self._wrench = None

    def cylinder_speed_limits(self) -> dict:
        """Data-sheet cylinder speeds (m/s) at rated engine speed: {group: (extend, retract)}, for
        mapping normalised actions onto target velocities (the limits scale with pump flow)."""
        h = self.cfg.hydraulics
        return {g: (getattr(h, g).v_extend, getattr(h, g).v_retract) for g in ("lift", "tilt", "steer")}

    def step(self, throttle=0.0, lift=0.0, tilt=0.0, steer=0.0, n_physics: int = 1) -> None:
        self.set_command(throttle, lift, tilt, steer)
        self.step_physics(n_physics)

    # ------------------------------------------------------------------ physics step
    def _th(self, th):
        # the Z-bar maths is only evaluated inside the bucket's joint range (an impact can push the
        # joint slightly past its limit for a step)
        return min(max(th, self._th_lo), self._th_hi)

    def _update_kinematics(self):
        q = self.q
        _, arm_l = self.lift_kin.length_and_arm(q[0])
        _, dLq, dLth = self.zbar.partials(q[0], self._th(q[1]))
        _, arm_s = self.steer_kin.length_and_arm(q[2])
        self._kin = (arm_l, dLq, dLth, arm_s)

    def _read_joints(self):
        js = self._p_states(self.body, self.j_all)
        self.q = [s[0] for s in js]
        self.qd = [s[1] for s in js]
        self.tau = [s[3] for s in js]

    def step_physics(self, n: int = 1) -> None:
        """Advance n physics steps of `dt` with the current command."""
        bc, body, cfg = self.bc, self.body, self.cfg
        dt = self.dt
        throttle, v_lift, v_tilt, v_steer = self.cmd
        hyd = cfg.hydraulics
        r = cfg.chassis.wheel_radius
        d = cfg.drivetrain
        motors = self._p_motors
        p_torque = self._p_ext_torque
        VEL, TORQUE, ZERO4 = p.VELOCITY_CONTROL, p.TORQUE_CONTROL, [0.0] * 4
        N_rr = cfg.drivetrain.rolling_resistance * self.mass_layout.total_mass * cfg.gravity / 4.0 * r
        for _ in range(n):
            q, qd = self.q, self.qd
            # ---- drivetrain
            w_wheels = qd[3:7]
            w_mean = 0.25 * (w_wheels[0] + w_wheels[1] + w_wheels[2] + w_wheels[3])
            if self.gear != self.engaged_gear:
                # shift inhibitor: a (down)shift that would over-rev the engine waits until it would not
                n_new = self.drivetrain.ratio(self.gear, self.direction)
                if abs(n_new * w_mean) <= self.drivetrain.w_max:
                    self.engaged_gear = self.gear
            T_total = self.drivetrain.step(throttle, self.engaged_gear, self.direction, w_mean, dt, self._J_wheels)
            w_e = self.drivetrain.w_e
            rpm = w_e / RPM
            wt = []
            for w in w_wheels:
                # rolling resistance (static load share, smoothed Coulomb) and driveline drag [shortcut]
                wt.append(0.25 * T_total - N_rr * math.tanh(w * r / 0.2) - d.wheel_damping * w)
            self._wheel_torque = wt
            k_t, c_t = cfg.tyre.stiffness, cfg.tyre.damping
            for i in range(4):  # tyre spring on the hub joints (+ = compressed): explicit force
                wt.append(-k_t * q[8 + i])
            # ---- hydraulics: velocity motors on boom, bucket, waist with force-limited torque
            fs = self.force_scale(rpm)
            flow = self.flow_scale(rpm)
            # lift
            arm_l, dLq, dLth, arm_s = self._kin  # cylinder kinematics at the current joint angles
            v = min(max(v_lift, -hyd.lift.v_retract * flow), hyd.lift.v_extend * flow)
            qd_boom = v / arm_l
            tau_boom = self.F_lift * fs * abs(arm_l)
            # tilt through the Z-bar: the cylinder rate also depends on the boom's rate
            v = min(max(v_tilt, -hyd.tilt.v_retract * flow), hyd.tilt.v_extend * flow)
            qd_bucket = (v - dLq * qd[0]) / dLth
            tau_bucket = self.F_tilt * fs * abs(dLth)
            # steer
            v = min(max(v_steer, -hyd.steer.v_retract * flow), hyd.steer.v_extend * flow)
            qd_waist = v / arm_s
            tau_waist = self.F_steer * fs * abs(arm_s)
            # a cylinder at its stroke end cannot move further: the joint stops there
            tv = [qd_boom, qd_bucket, qd_waist]
            for i in range(3):
                lo, hi = self._limits[i]
                if (q[i] >= hi and tv[i] > 0.0) or (q[i] <= lo and tv[i] < 0.0):
                    tv[i] = 0.0
            motors(body, self.j_hyd, VEL, targetVelocities=tv,
                                         forces=[tau_boom, tau_bucket, tau_waist])
            motors(body, self.j_torque, TORQUE, forces=wt)
            # tyre damper: a velocity motor towards 0 whose force limit is c |v|. It gives the damper's
            # force but, solved inside the step, can never reverse the motion (an explicit damper of
            # this size on the 1.1 t wheel is unstable at dt = 1/64 s)
            motors(body, self.j_tyres, VEL, targetVelocities=ZERO4, forces=[c_t * abs(qd[8 + i]) for i in range(4)])
            # the tilt cylinder pushes on the front frame and on the Z-bar crank (on the boom): besides
            # the bucket torque F dL/dq_bucket (the bucket motor) it exerts F dL/dq_boom on the boom
            # joint; applied as a torque couple on boom and front frame about the boom axis, with F
            # from the last step
            T_tb = self._hyd_force[1] * dLq
            if T_tb != 0.0:
                m = p.getMatrixFromQuaternion(self._p_link(body, self.j_waist, computeForwardKinematics=1)[5])
                ax = (-m[1] * T_tb, -m[4] * T_tb, -m[7] * T_tb)  # boom axis = front frame -y
                p_torque(body, self.j_boom, ax, p.WORLD_FRAME)
                p_torque(body, self.j_waist, (-ax[0], -ax[1], -ax[2]), p.WORLD_FRAME)
            if self._wrench is not None:
                pos = bc.getLinkState(body, self.j_bucket, computeForwardKinematics=1)[4]
                bc.applyExternalForce(body, self.j_bucket, self._wrench[0], pos, bc.WORLD_FRAME)
                bc.applyExternalTorque(body, self.j_bucket, self._wrench[1], bc.WORLD_FRAME)
            self._p_step()
            self._read_joints()
            q, qd, tau = self.q, self.qd, self.tau
            # ---- energy (work over this step with the post-step rates)
            e = self.energy
            e.lift += abs(tau[0] * qd[0]) * dt
            e.steer += abs(tau[2] * qd[2]) * dt
            e.engine += max(self.drivetrain.T_engine, 0.0) * self.drivetrain.w_e * dt
            # cylinder forces and velocities from the joint torques (virtual work)
            self._update_kinematics()
            arm_l, dLq, dLth, arm_s = self._kin
            self._hyd_force = [tau[0] / arm_l, tau[1] / dLth, tau[2] / arm_s]
            self._hyd_vel = [arm_l * qd[0], dLq * qd[0] + dLth * qd[1], arm_s * qd[2]]
            e.tilt += abs(self._hyd_force[1] * self._hyd_vel[1]) * dt  # F v of the tilt cylinder
            # ---- events over the control interval
            if not self._spin_since_mark and self.wheels_spinning():
                self._spin_since_mark = True
            if self.walls is not None:
                c, f = self.wall_contact()
                if c:
                    self._contact_since_mark = True
                    self._max_wall_force_since_mark = max(self._max_wall_force_since_mark, f)
            self.time += dt
            self.steps += 1

    # ------------------------------------------------------------------ sensors
    def cylinder_lengths(self) -> dict:
        """Current lengths (m) of the lift, tilt and the two steering cylinders."""
        q = self.q
        ll, lr = self.steer_kin.lengths(q[2])
        return {"lift": self.lift_kin.length(q[0]), "tilt": self.zbar.length(q[0], self._th(q[1])),
                "steer_left": ll, "steer_right": lr}

    def actuator_state(self) -> dict:
        """Positions, velocities and forces of the actuated joints.

        joint_pos / joint_vel / joint_torque: boom, bucket, waist (rad, rad/s, N m) and the four
        wheels (front-left, front-right, rear-left, rear-right; angle, rad/s, applied drive torque).
        cylinder_*: lift (pair), tilt, steer (equivalent cylinder) - length (m), velocity (m/s),
        force (N, the group's total)."""
        L = self.cylinder_lengths()
        return {
            "joint_pos": np.array(self.q[:7]), "joint_vel": np.array(self.qd[:7]),
            "joint_torque": np.array(self.tau[:3] + list(self._wheel_torque[:4])),
            "cylinder_pos": np.array([L["lift"], L["tilt"], 0.5 * (L["steer_right"] - L["steer_left"])]),
            "cylinder_vel": np.array(self._hyd_vel), "cylinder_force": np.array(self._hyd_force),
        }

    @property
    def boom_angle(self) -> float:
        return self.q[0]

    @property
    def bucket_angle(self) -> float:
        return self.q[1]

    @property
    def articulation_angle(self) -> float:
        return self.q[2]

    def wheel_speeds(self) -> np.ndarray:
        """Wheel spin rates (rad/s, + rolls forward): FL, FR, RL, RR."""
        return np.array(self.qd[3:7])

    def center_shaft_speed(self) -> float:
        """Gearbox output (centre shaft) speed, rad/s: axle ratio x mean wheel speed (open diffs)."""
        return self.cfg.drivetrain.axle_ratio * float(np.mean(self.qd[3:7]))

    @property
    def engine_rpm(self) -> float:
        return self.drivetrain.rpm

    def base_pose(self):
        """(position, quaternion xyzw) of the rear frame's link frame (on the waist joint axis)."""
        com, orn = self.bc.getBasePositionAndOrientation(self.body)
        return np.array(com) - quat_to_matrix(orn) @ self._base_inertial_offset, np.array(orn)

    def front_frame_pose(self):
        ls = self.bc.getLinkState(self.body, self.j_waist, computeForwardKinematics=1)
        return np.array(ls[4]), np.array(ls[5])

    def base_velocity(self):
        """(linear velocity of the rear frame's CoM, angular velocity), world frame."""
        v, w = self.bc.getBaseVelocity(self.body)
        return np.array(v), np.array(w)

    def forward_speed(self) -> float:
        """Speed of the rear frame along its heading (m/s)."""
        v, _ = self.bc.getBaseVelocity(self.body)
        _, orn = self.bc.getBasePositionAndOrientation(self.body)
        m = p.getMatrixFromQuaternion(orn)
        return v[0] * m[0] + v[1] * m[3] + v[2] * m[6]

    def wheel_slip(self) -> np.ndarray:
        """Per wheel slip s = (w r - v) / max(|w r|, |v|, eps), v the wheel centre's ground speed
        along the wheel's rolling direction (horizontal, perpendicular to its axle). FL, FR, RL, RR."""
        r = self.cfg.chassis.wheel_radius
        states = self._p_links(self.body, self.j_wheels, computeLinkVelocity=1, computeForwardKinematics=1)
        out = np.empty(4)
        for i, st in enumerate(states):
            m = p.getMatrixFromQuaternion(st[5])
            ay = (m[1], m[4])  # axle (link y) in world xy
            fwd = (ay[1], -ay[0])  # rolling direction: axle x up
            n = math.hypot(*fwd) or 1.0
            v = (st[6][0] * fwd[0] + st[6][1] * fwd[1]) / n
            wr = self.qd[3 + i] * r
            out[i] = (wr - v) / max(abs(wr), abs(v), 1e-3)
            if max(abs(wr), abs(v)) < self.cfg.sensors.slip_min_speed:
                out[i] = 0.0
        return out

    def wheels_spinning(self) -> bool:
        """True when any wheel's |slip| exceeds `sensors.slip_threshold` (see wheel_slip)."""
        return bool(np.any(np.abs(self.wheel_slip()) > self.cfg.sensors.slip_threshold))

    def wheel_loads(self) -> np.ndarray:
        """Normal force of the floor on each wheel (N, wheel order of j_wheels) after the last step."""
        loads = np.zeros(len(self.j_wheels))
        for c in self._p_contacts(self.body, self.floor):
            if c[3] in self.j_wheels:
                loads[self.j_wheels.index(c[3])] += c[9]
        return loads

    def wall_contact(self):
        """(in contact with a drift wall/roof/end wall, summed normal force in N)."""
        if self.walls is None:
            return False, 0.0
        cps = self._p_contacts(self.body, self.walls)
        if not cps:
            return False, 0.0
        return True, float(sum(c[9] for c in cps))

    def lidar_rays(self):
        """(origins (R,3), unit directions (R,3)) of the lidar rays, world frame. The sensor sits on
        the front frame at `sensors.lidar_origin` (vehicle frame: rel. the waist's ground point);
        rays lie in the front frame's horizontal plane at `lidar_angles_deg` (0 = straight ahead,
        + = left)."""
        pos, orn = self.front_frame_pose()
        Rm = quat_to_matrix(orn)
        o_local = np.array(self.cfg.sensors.lidar_origin) - np.array([0.0, 0.0, self.cfg.chassis.waist_height])
        origin = pos + Rm @ o_local
        a = np.radians(self.cfg.sensors.lidar_angles_deg)
        dirs = (Rm @ np.stack([np.cos(a), np.sin(a), np.zeros_like(a)])).T
        return np.repeat(origin[None], len(a), axis=0), dirs

    def lidar(self) -> np.ndarray:
        """Distances (m) along the lidar rays to the drift's walls/roof/face; `lidar_range` if no hit.
        The vehicle's links are in their own collision group (VEHICLE_GROUP) that the rays' filter
        mask excludes, so a ray never hits the vehicle, even when it starts inside the raised bucket. The muck pile is not a PyBullet body: the coupled world takes
        the minimum of these distances and its own ray/heightfield intersections (`lidar_rays`)."""
        origins, dirs = self.lidar_rays()
        rng = self.cfg.sensors.lidar_range
        res = self.bc.rayTestBatch([list(o) for o in origins], [list(o + d * rng) for o, d in zip(origins, dirs)],
                                   collisionFilterMask=RAY_MASK)
        return np.array([h[2] * rng if h[0] >= 0 else rng for h in res])

    def bucket_pose(self):
        """(position, quaternion xyzw) of the bucket link frame: origin on the boom-bucket pivot axis
        (centre), x towards the cutting edge, z up when the bucket is flat. `bucket_geometry()` is
        expressed in this frame."""
        ls = self.bc.getLinkState(self.body, self.j_bucket, computeForwardKinematics=1)
        return np.array(ls[4]), np.array(ls[5])

    def bucket_velocity(self):
        """(linear velocity of the bucket link frame origin, angular velocity), world frame."""
        return self.bucket_state()[2:]

    def bucket_state(self):
        """`bucket_pose()` and `bucket_velocity()` from one PyBullet query: (position, quaternion xyzw, linear
        velocity of the link frame origin, angular velocity), world frame (the coupling's per-physics-step read)."""
        ls = self.bc.getLinkState(self.body, self.j_bucket, computeLinkVelocity=1, computeForwardKinematics=1)
        (vx, vy, vz), (wx, wy, wz) = ls[6], ls[7]
        rx, ry, rz = (a - b for a, b in zip(ls[4], ls[0]))  # from the CoM to the link frame origin
        # v_com + w x r, written out (np.cross costs ~20 us a call, and this runs every physics step)
        return (np.array(ls[4]), np.array(ls[5]),
                np.array([vx + (wy * rz - wz * ry), vy + (wz * rx - wx * rz), vz + (wx * ry - wy * rx)]),
                np.array([wx, wy, wz]))

    def bucket_geometry(self) -> ToolGeometry:
        """The bucket as plates + inner-hull points + cutting edge, in the bucket link frame."""
        return self.tool

    def bucket_tip(self) -> np.ndarray:
        """World position of the cutting edge's midpoint."""
        pos, orn = self.bucket_pose()
        a, b = (np.array(x) for x in self.tool.cutting_edge)
        return pos + quat_to_matrix(orn) @ (0.5 * (a + b))

    def vehicle_boxes(self):
        """The vehicle's collision shapes as world boxes [(center (3,), R (3, 3), half_extents (3,))],
        the wheels as their bounding boxes (for rendering the machine into depth cameras)."""
        layout = self.__dict__.get("_box_layout")
        if layout is None:  # the boxes in their links' frames (constant, built once) and the links to query
            link_ids = {"rear_frame": -1, **self.link}
            layout = [(link_ids[name], np.array(c, float),
                       np.array(p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))).reshape(3, 3),
                       0.5 * np.array(size)) for name, c, rpy, size in self.mass_layout.boxes]
            links = sorted({j for j, *_ in layout if j != -1})
            self._box_layout = layout = (layout, links, links + list(self.j_wheels))
        boxes, links, query = layout
        # one PyBullet query for every link (the same link states as one getLinkState call each)
        ls = self._p_links(self.body, query, computeForwardKinematics=1)
        states = {}
        if any(j == -1 for j, *_ in boxes):
            pos, orn = self.base_pose()
            states[-1] = (pos, np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3))
        for j, s_ in zip(links, ls):
            states[j] = (np.array(s_[4]), np.array(p.getMatrixFromQuaternion(s_[5])).reshape(3, 3))
        out = []
        for j, c, Rl, he in boxes:
            pos, R = states[j]
            out.append((pos + R @ c, R @ Rl, he.copy()))
        r, w = self.cfg.chassis.wheel_radius, self.cfg.chassis.wheel_width
        for s_ in ls[len(links):]:
            out.append((np.array(s_[4]), np.array(p.getMatrixFromQuaternion(s_[5])).reshape(3, 3), np.array([r, 0.5 * w, r])))
        return out

    def lift_fraction(self) -> float:
        """0 = boom fully lowered, 1 = fully raised."""
        return self.q[0] / math.radians(self.cfg.chassis.boom_range_deg)

    def tilt_fraction(self) -> float:
        """0 = bucket fully dumped, 1 = fully curled (relative to the boom)."""
        return (self.q[1] - self._th_lo) / (self._th_hi - self._th_lo)

    def tilt_flat_fraction(self) -> float:
        """The tilt_fraction at which the bucket floor would be level (world), at the current boom
        angle and machine pitch."""
        _, orn = self.bucket_pose()
        pitch_up = math.atan2(quat_to_matrix(orn)[2, 0], math.hypot(*quat_to_matrix(orn)[:2, 0]))
        th_flat = self.q[1] - pitch_up
        return (th_flat - self._th_lo) / (self._th_hi - self._th_lo)

    def front_yaw(self) -> float:
        """Heading of the front frame (rad, 0 = +x)."""
        _, orn = self.front_frame_pose()
        m = quat_to_matrix(orn)
        return math.atan2(m[1, 0], m[0, 0])

    def front_speed(self) -> float:
        """Forward speed (m/s) of the front frame's origin (the waist joint) along its heading."""
        ls = self._p_link(self.body, self.j_waist, computeLinkVelocity=1, computeForwardKinematics=1)
        m = quat_to_matrix(ls[5])
        w = np.array(ls[7])
        v = np.array(ls[6]) + np.cross(w, np.array(ls[4]) - np.array(ls[0]))
        return float(v @ m[:, 0])

    # ------------------------------------------------------------------ energy and events
    def pop_control_step(self) -> dict:
        """Work since the previous call (per group and the paper's p_w), whether any wheel span or a
        wall was touched in that interval (checked every physics step) and the largest summed wall
        normal force; then starts a new interval. Call once per control step."""
        e, m = self.energy, self._energy_mark
        out = {g: getattr(e, g) - getattr(m, g) for g in GROUPS}
        out["p_w"] = out["tilt"] + out["lift"] + out["steer"] + out["engine"] / 5.0
        out["wheel_spin"] = self._spin_since_mark
        out["wall_contact"] = self._contact_since_mark
        out["wall_force"] = self._max_wall_force_since_mark
        self._energy_mark = Energy(**{g: getattr(e, g) for g in GROUPS})
        self._spin_since_mark = False
        self._contact_since_mark = False
        self._max_wall_force_since_mark = 0.0
        return out

    def state_vector(self) -> np.ndarray:
        """Every joint's position and velocity, the base pose and velocity, the engine speed and the
        energy totals: for reproducibility checks."""
        bc = self.bc
        pos, orn = bc.getBasePositionAndOrientation(self.body)
        v, w = bc.getBaseVelocity(self.body)
        e = self.energy
        return np.array(list(pos) + list(orn) + list(v) + list(w) + self.q + self.qd
                        + [self.drivetrain.w_e, e.tilt, e.lift, e.steer, e.engine])

    def structure(self) -> dict:
        """What was actually built (see docs/vehicle.md, "Structure")."""
        bc = self.bc
        nj = bc.getNumJoints(self.body)
        types = [bc.getJointInfo(self.body, j)[2] for j in range(nj)]
        return {"bodies": nj + 1, "joints": nj,
                "revolute": sum(t == bc.JOINT_REVOLUTE for t in types),
                "prismatic": sum(t == bc.JOINT_PRISMATIC for t in types),
                "closed_loops": 0,
                # boom, bucket, waist (hydraulic, through 5 modelled cylinders) + 4 driven wheels
                "actuated_joints": 7, "hydraulic_cylinders": 5, "sprung_tyre_joints": 4,
                "mass_kg": sum(bc.getDynamicsInfo(self.body, j)[0] for j in range(-1, nj)),
                "bucket_volume_m3": round(self.bucket_volume, 3)}

    def add_static_box(self, center, half_extents, friction: float = 0.6) -> int:
        """A fixed box obstacle in this world (tests, rigs); returns its body id."""
        bc = self.bc
        s = bc.createCollisionShape(bc.GEOM_BOX, halfExtents=[float(v) for v in half_extents])
        b = bc.createMultiBody(0, s, -1, [float(v) for v in center], [0, 0, 0, 1])
        bc.changeDynamics(b, -1, lateralFriction=friction)
        return b

    def anchor_rear_frame(self) -> int:
        """Fix the rear frame to the world where it is (a test rig, e.g. for breakout force)."""
        pos, orn = self.bc.getBasePositionAndOrientation(self.body)
        cid = self.bc.createConstraint(self.body, -1, -1, -1, self.bc.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos,
                                       childFrameOrientation=orn)
        self.bc.changeConstraint(cid, maxForce=1.0e10)
        return cid

    def close(self) -> None:
        """Disconnect the physics client and remove the temporary URDF (idempotent). A Loader
        left unclosed is released when collected or at interpreter exit, quietly."""
        fin = getattr(self, "_finalizer", None)
        if fin is not None:
            fin()  # _Owned.release, once
        self.bc = None
        self.urdf_path = None
