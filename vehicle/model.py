"""The ST18 multibody, written as a URDF from `VehicleConfig`, plus its mass properties and
the bucket as a `ToolGeometry`.

Tree (PyBullet: base + 12 links, 12 joints):

    rear_frame (base, frame at the waist joint)
    |-- waist (revolute z, +- articulation limit)      -> front_frame
    |   |-- front_{left,right}_tyre (prismatic z, tyre spring-damper) -> hub
    |   |   `-- front_{left,right}_axle (continuous y)  -> wheel
    |   `-- boom_joint (revolute, axis -y: + raises)   -> boom
    |       `-- bucket_joint (revolute, axis -y: + curls) -> bucket
    `-- rear_oscillation (revolute x, +- 8 deg, passive) -> rear_axle
        `-- rear_{left,right}_tyre (prismatic z) -> hub -> rear_{left,right}_axle (continuous y) -> wheel

The tyres' vertical compliance is the prismatic "tyre" joint between the frame/axle and the
wheel hub (a spring-damper applied in Python every step); the tyre-floor contact itself is
rigid (Bullet's soft contacts make a rolling cylinder accelerate by itself, see docs).

Each link's frame sits on its joint axis; inertial frames sit at the body's centre of mass.
"""
from __future__ import annotations

import math
import os
import tempfile

import numpy as np

from lhd_common.geometry import BoxPart, ToolGeometry
from .config import VehicleConfig

WHEELS = ["front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel"]
HUBS = [w.replace("wheel", "hub") for w in WHEELS]
LINKS = ["front_frame", "boom", "bucket", "rear_axle"] + HUBS + WHEELS


TYRE_TRAVEL = 0.2  # m, maximum tyre deflection (the joint's upper limit) [ours]
HUB_MASS = 150.0  # kg of each wheel's mass put on its hub (the sprung-tyre joint's child) [ours]


def _box_inertia(m, sx, sy, sz):
    return (m * (sy * sy + sz * sz) / 12.0, m * (sx * sx + sz * sz) / 12.0, m * (sx * sx + sy * sy) / 12.0)


def _f(v):
    return " ".join(f"{float(x):.6g}" for x in v)


def bucket_parts(cfg: VehicleConfig) -> list[BoxPart]:
    """The bucket's five plates as boxes in the bucket link frame (pivot origin, bucket flat)."""
    b = cfg.bucket
    t = b.plate
    hw = 0.5 * b.width
    lip_len = 0.30
    fx0, fx1 = b.back_x, b.lip_x - lip_len
    parts = [
        BoxPart((0.5 * (fx0 + fx1), 0.0, b.floor_z - 0.5 * t), (0.5 * (fx1 - fx0), hw, 0.5 * t), name="floor"),
        BoxPart((b.lip_x - 0.5 * lip_len, 0.0, b.floor_z - 0.05), (0.5 * lip_len, hw, 0.05), name="cutting_edge"),
        BoxPart((b.back_x - 0.5 * t, 0.0, 0.5 * (b.floor_z - t + b.top_z)), (0.5 * t, hw, 0.5 * (b.top_z - b.floor_z + t)),
                name="back"),
    ]
    # side plates: one box each, spanning the back plate to the side's front-top corner in x and
    # the floor to the mean of the top heights in z (the real plates are trapezoids) [shortcut]
    sx0, sx1 = b.back_x, b.side_top_front[0] + 0.25
    sz0, sz1 = b.floor_z, 0.5 * (b.top_z + b.side_top_front[1])
    for s, name in ((1.0, "side_left"), (-1.0, "side_right")):
        parts.append(BoxPart((0.5 * (sx0 + sx1), s * (hw - 0.5 * t), 0.5 * (sz0 + sz1)),
                             (0.5 * (sx1 - sx0), 0.5 * t, 0.5 * (sz1 - sz0)), name=name))
    return parts


def bucket_hull_points(cfg: VehicleConfig) -> np.ndarray:
    """(8, 3) corners of the bucket's inner volume (the loaded-material hull), bucket frame."""
    b = cfg.bucket
    iw = 0.5 * b.width - b.plate
    prof = [(b.back_x, b.floor_z), (b.lip_x, b.floor_z), tuple(b.side_top_front), (b.back_x, b.top_z)]
    return np.array([(x, y, z) for y in (iw, -iw) for (x, z) in prof], dtype=float)


def bucket_volume(cfg: VehicleConfig) -> float:
    """Inner volume (m^3) of the hull: profile area (shoelace) times inner width."""
    pts = bucket_hull_points(cfg)[:4][:, [0, 2]]
    x, z = pts[:, 0], pts[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1)))
    return float(area * 2 * (0.5 * cfg.bucket.width - cfg.bucket.plate))


def bucket_tool_geometry(cfg: VehicleConfig) -> ToolGeometry:
    b = cfg.bucket
    iw = 0.5 * b.width - b.plate
    edge = ((b.lip_x, iw, b.floor_z), (b.lip_x, -iw, b.floor_z))
    return ToolGeometry(parts=tuple(bucket_parts(cfg)), hull_points=bucket_hull_points(cfg), cutting_edge=edge)


class MassLayout:
    """Masses, CoM positions (vehicle frame, machine straight, boom lowest) and box sizes.

    The rear frame's CoM x is solved so that the empty machine puts `front_axle_load_fraction`
    of its weight on the front axle (the paper's 'bodies matched to the centre of mass')."""

    def __init__(self, cfg: VehicleConfig):
        m, ch, b = cfg.mass, cfg.chassis, cfg.bucket
        r, wb = ch.wheel_radius, ch.wheelbase
        bp = ch.boom_pivot
        ep = ch.bucket_pivot
        self.bodies = {
            "front_frame": (m.front_frame, np.array([1.5, 0.0, 1.3])),
            "boom": (m.boom, np.array([0.5 * (bp[0] + ep[0]), 0.0, 0.5 * (bp[1] + ep[1])])),
            "bucket": (m.bucket, np.array([ep[0] + 0.9, 0.0, ep[1] + 0.5 * (b.floor_z + b.top_z) - 0.2])),
            "rear_axle": (m.rear_axle, np.array([-0.5 * wb, 0.0, r])),
        }
        for n in WHEELS:
            x = 0.5 * wb if n.startswith("front") else -0.5 * wb
            y = 0.5 * ch.track if "left" in n else -0.5 * ch.track
            self.bodies[n] = (m.wheel - HUB_MASS, np.array([x, y, r]))
            self.bodies[n.replace("wheel", "hub")] = (HUB_MASS, np.array([x, y, r]))
        # solve the rear frame CoM x from the static axle-load split (axles at +-wb/2)
        M = m.total
        moment = sum(mi * (c[0] + 0.5 * wb) for mi, c in self.bodies.values())
        xr = (wb * M * m.front_axle_load_fraction - moment) / m.rear_frame - 0.5 * wb
        self.bodies["rear_frame"] = (m.rear_frame, np.array([xr, 0.0, 1.45]))
        self.total_mass = sum(mi for mi, _ in self.bodies.values())
        self.com = sum(mi * c for mi, c in self.bodies.values()) / self.total_mass


def build_urdf(cfg: VehicleConfig) -> tuple[str, MassLayout]:
    """The URDF text of the loader and its mass layout."""
    ch, b = cfg.chassis, cfg.bucket
    lay = MassLayout(cfg)
    r, wb, tr, wh = ch.wheel_radius, ch.wheelbase, ch.track, ch.waist_height
    bp = np.array([ch.boom_pivot[0], 0.0, ch.boom_pivot[1]])
    ep = np.array([ch.bucket_pivot[0], 0.0, ch.bucket_pivot[1]])
    waist = np.array([0.0, 0.0, wh])
    rear_axle_origin = np.array([-0.5 * wb, 0.0, r])

    def inertial(name, frame_origin, size, rpy=(0, 0, 0)):
        mass, com = lay.bodies[name]
        ixx, iyy, izz = _box_inertia(mass, *size)
        return (f'<inertial><origin xyz="{_f(com - frame_origin)}" rpy="{_f(rpy)}"/><mass value="{mass:.6g}"/>'
                f'<inertia ixx="{ixx:.6g}" iyy="{iyy:.6g}" izz="{izz:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>')

    boxes = []  # (link, center in link frame, rpy, full size) of every collision box

    def box(center, size, rpy=(0, 0, 0), vis=True):
        boxes.append((current[0], tuple(float(c) for c in center), tuple(float(r) for r in rpy),
                      tuple(float(v) for v in size)))
        g = f'<origin xyz="{_f(center)}" rpy="{_f(rpy)}"/><geometry><box size="{_f(size)}"/></geometry>'
        return f"<collision>{g}</collision>" + (f"<visual>{g}</visual>" if vis else "")

    parts = []
    current = ["rear_frame"]
    # rear frame (base): engine, transmission, cab, counterweight
    rf_x0, rf_x1 = -ch.rear_length, -0.5
    rf_size = (rf_x1 - rf_x0, 2 * ch.frame_half_width, 1.8)
    parts.append('<link name="rear_frame">' + inertial("rear_frame", waist, rf_size)
                 + box(np.array([0.5 * (rf_x0 + rf_x1), 0.0, 0.6 + 0.9]) - waist, rf_size) + "</link>")
    # front frame
    ff_size = (2.5, 2.0, 1.4)
    current[0] = "front_frame"
    parts.append('<link name="front_frame">' + inertial("front_frame", waist, ff_size)
                 + box(np.array([1.75, 0.0, 0.6 + 0.7]) - waist, ff_size) + "</link>")
    # boom: one box along the pivot line (the two arms and cross tube)
    d = ep - bp
    blen = float(np.linalg.norm(d))
    pitch = math.atan2(-d[2], d[0])  # URDF rpy pitch about +y
    boom_size = (blen + 0.4, ch.boom_width, 0.5)
    current[0] = "boom"
    parts.append('<link name="boom">' + inertial("boom", bp, boom_size, (0, pitch, 0))
                 + box(0.5 * d, boom_size, (0, pitch, 0)) + "</link>")
    # bucket: the plates (compound collision shape)
    current[0] = "bucket"
    bk_xml = "".join(box(np.array(pp.center), 2 * np.array(pp.half_extents)) for pp in bucket_parts(cfg))
    parts.append('<link name="bucket">' + inertial("bucket", ep, (b.lip_x, b.width, b.top_z - b.floor_z)) + bk_xml + "</link>")
    # rear axle
    current[0] = "rear_axle"
    parts.append('<link name="rear_axle">' + inertial("rear_axle", rear_axle_origin, (0.6, tr - ch.wheel_width, 0.6))
                 + box((0, 0, 0), (0.6, tr - ch.wheel_width, 0.6)) + "</link>")
    # hubs (carry the tyre spring) and wheels: cylinders about y (URDF cylinders run along z)
    for n in HUBS:
        mass = lay.bodies[n][0]
        parts.append(f'<link name="{n}"><inertial><origin xyz="0 0 0"/><mass value="{mass:.6g}"/>'
                     f'<inertia ixx="10" iyy="10" izz="10" ixy="0" ixz="0" iyz="0"/></inertial></link>')
    for n in WHEELS:
        mass, com = lay.bodies[n]
        ia = 0.6 * cfg.mass.wheel * r * r  # tyre mass sits near the rim [approx]
        it = max(mass * (3 * r * r + ch.wheel_width ** 2) / 12.0, 0.55 * ia)  # valid inertia tensor
        g = (f'<origin xyz="0 0 0" rpy="{math.pi / 2:.9f} 0 0"/>'
             f'<geometry><cylinder radius="{r:.6g}" length="{ch.wheel_width:.6g}"/></geometry>')
        parts.append(f'<link name="{n}"><inertial><origin xyz="0 0 0"/><mass value="{mass:.6g}"/>'
                     f'<inertia ixx="{it:.6g}" iyy="{ia:.6g}" izz="{it:.6g}" ixy="0" ixz="0" iyz="0"/></inertial>'
                     f"<collision>{g}</collision><visual>{g}</visual></link>")

    def joint(name, jtype, parent, child, origin, axis, lo=None, hi=None, effort=1e9, vel=100.0):
        lim = ""
        if lo is not None:
            lim = f'<limit lower="{lo:.9g}" upper="{hi:.9g}" effort="{effort:.6g}" velocity="{vel:.6g}"/>'
        return (f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
                f'<origin xyz="{_f(origin)}" rpy="0 0 0"/><axis xyz="{_f(axis)}"/>{lim}</joint>')

    art = math.radians(ch.articulation_limit_deg)
    osc = math.radians(ch.rear_axle_oscillation_deg)
    bk_lo, bk_hi = (math.radians(v) for v in ch.bucket_range_deg)
    J = [
        joint("waist", "revolute", "rear_frame", "front_frame", (0, 0, 0), (0, 0, 1), -art, art),
        joint("front_left_tyre", "prismatic", "front_frame", "front_left_hub",
              np.array([0.5 * wb, 0.5 * tr, r]) - waist, (0, 0, 1), -0.1, TYRE_TRAVEL),
        joint("front_right_tyre", "prismatic", "front_frame", "front_right_hub",
              np.array([0.5 * wb, -0.5 * tr, r]) - waist, (0, 0, 1), -0.1, TYRE_TRAVEL),
        joint("front_left_axle", "continuous", "front_left_hub", "front_left_wheel", (0, 0, 0), (0, 1, 0)),
        joint("front_right_axle", "continuous", "front_right_hub", "front_right_wheel", (0, 0, 0), (0, 1, 0)),
        joint("boom_joint", "revolute", "front_frame", "boom", bp - waist, (0, -1, 0), 0.0, math.radians(ch.boom_range_deg)),
        joint("bucket_joint", "revolute", "boom", "bucket", ep - bp, (0, -1, 0), bk_lo, bk_hi),
        joint("rear_oscillation", "revolute", "rear_frame", "rear_axle", rear_axle_origin - waist, (1, 0, 0), -osc, osc),
        joint("rear_left_tyre", "prismatic", "rear_axle", "rear_left_hub", (0, 0.5 * tr, 0), (0, 0, 1), -0.1, TYRE_TRAVEL),
        joint("rear_right_tyre", "prismatic", "rear_axle", "rear_right_hub", (0, -0.5 * tr, 0), (0, 0, 1), -0.1,
              TYRE_TRAVEL),
        joint("rear_left_axle", "continuous", "rear_left_hub", "rear_left_wheel", (0, 0, 0), (0, 1, 0)),
        joint("rear_right_axle", "continuous", "rear_right_hub", "rear_right_wheel", (0, 0, 0), (0, 1, 0)),
    ]
    urdf = '<?xml version="1.0"?><robot name="scooptram_st18">' + "".join(parts) + "".join(J) + "</robot>"
    lay.boxes = boxes
    return urdf, lay


def write_urdf(cfg: VehicleConfig, directory: str | None = None) -> tuple[str, MassLayout]:
    urdf, lay = build_urdf(cfg)
    directory = directory or tempfile.mkdtemp(prefix="lhd_st18_")
    path = os.path.join(directory, "st18.urdf")
    with open(path, "w") as fh:
        fh.write(urdf)
    return path, lay
