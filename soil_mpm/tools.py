"""Tool shapes for soil_mpm (the vehicle package hands over its own bucket as a ToolGeometry;
these are for the demo, the benchmark, tests and validation scenarios)."""
from __future__ import annotations

import numpy as np

from lhd_common.geometry import BoxPart, ToolGeometry


def make_bucket(width: float = 3.5, depth: float = 1.8, height: float = 1.4, thickness: float = 0.05) -> ToolGeometry:
    """A box-like loader bucket in its own frame: x points out of the opening, z up, the origin
    on the cutting edge (the front edge of the floor plate), y across.

    Floor plate x in [-depth, 0] at z in [-thickness, 0]; back plate at x = -depth; two side
    plates at y = +-width/2. Hull (loaded volume): x in [-depth, 0], |y| <= width/2 - thickness,
    z in [0, height]. Default 3.5 x 1.8 x 1.4 m ~ 8.8 m^3 (ST18 class bucket [approx]).
    """
    for name, v in (("width", width), ("depth", depth), ("height", height), ("thickness", thickness)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"make_bucket: '{name}' must be > 0, got {v}")
    if thickness * 4 > min(width, depth, height):
        raise ValueError("make_bucket: plates too thick for the bucket size")
    t, hw = thickness, width / 2
    parts = (
        BoxPart((-depth / 2, 0.0, -t / 2), (depth / 2, hw, t / 2), name="floor"),
        BoxPart((-depth - t / 2, 0.0, height / 2), (t / 2, hw, height / 2 + t), name="back"),
        BoxPart((-depth / 2, hw - t / 2, height / 2), (depth / 2, t / 2, height / 2), name="side_left"),
        BoxPart((-depth / 2, -hw + t / 2, height / 2), (depth / 2, t / 2, height / 2), name="side_right"),
    )
    iy = hw - t
    hull = np.array([[x, y, z] for x in (-depth, 0.0) for y in (-iy, iy) for z in (0.0, height)], dtype=float)
    return ToolGeometry(parts=parts, hull_points=hull, cutting_edge=((0.0, -hw, 0.0), (0.0, hw, 0.0)))


def make_plate(center, half_extents, quat=(0.0, 0.0, 0.0, 1.0)) -> ToolGeometry:
    """A single oriented box as a tool (tool frame = world frame at identity pose)."""
    return ToolGeometry(parts=(BoxPart(tuple(center), tuple(half_extents), tuple(quat), name="plate"),))


def hull_world(tool: ToolGeometry, pos, quat) -> np.ndarray:
    """The tool's hull points in the world frame for a pose (position, quaternion xyzw)."""
    from lhd_common.geometry import quat_to_matrix
    R = quat_to_matrix(quat)
    return np.asarray(tool.hull_points, dtype=float) @ R.T + np.asarray(pos, dtype=float)
