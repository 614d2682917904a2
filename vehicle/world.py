"""The drift as static PyBullet bodies, built from `lhd_common.drift.DriftGeometry`.

* floor: an infinite plane at z = 0 (friction `floor_friction`);
* walls: one static body whose compound shape holds the two side walls (y = +-width/2, up to
  `wall_height`), the circular roof arc as `n_roof` flat box segments (chords of the arc, their
  inner faces on the chords) and the end wall at x = length. Walls run from x = `back_x` (behind
  the drift's x = 0, so that a reversing machine does not leave it) to the face.
The muck pile is not a PyBullet body: it lives in the soil model.
"""
from __future__ import annotations

import math

from lhd_common.drift import DriftGeometry

WALL_T = 1.0  # m, wall/roof box thickness outside the drift


def build_floor(bc, drift: DriftGeometry | None, friction: float | None = None) -> int:
    shape = bc.createCollisionShape(bc.GEOM_PLANE)
    body = bc.createMultiBody(0, shape, -1, [0, 0, 0], [0, 0, 0, 1])
    mu = friction if friction is not None else (drift.floor_friction if drift is not None else 0.8)
    bc.changeDynamics(body, -1, lateralFriction=mu, restitution=0.0)
    return body


def build_walls(bc, drift: DriftGeometry, back_x: float = -30.0, n_roof: int = 8) -> int:
    hw, L = drift.half_width, drift.length
    x0 = min(back_x, 0.0)
    lx = L - x0
    cx = 0.5 * (x0 + L)
    he, pos, orn = [], [], []
    # side walls
    for s in (1.0, -1.0):
        he.append([0.5 * lx, 0.5 * WALL_T, 0.5 * (drift.wall_height + WALL_T)])
        pos.append([cx, s * (hw + 0.5 * WALL_T), 0.5 * (drift.wall_height - WALL_T)])
        orn.append([0, 0, 0, 1])
    # roof arc: chord boxes; the arc runs over angles +-phi0 about the roof centre (y = 0, zc)
    R, zc = drift.roof_radius, drift.roof_center_z
    phi0 = math.asin(hw / R)
    for i in range(n_roof):
        a0 = -phi0 + 2 * phi0 * i / n_roof
        a1 = -phi0 + 2 * phi0 * (i + 1) / n_roof
        am, da = 0.5 * (a0 + a1), 0.5 * (a1 - a0)
        chord_half = R * math.sin(da) + 0.05  # small overlap between segments
        rc = R * math.cos(da) + 0.5 * WALL_T
        he.append([0.5 * lx, chord_half, 0.5 * WALL_T])
        pos.append([cx, rc * math.sin(am), zc + rc * math.cos(am)])
        # the box's local z points along the radius at angle am (measured from +z towards +y)
        orn.append([math.sin(-am / 2), 0.0, 0.0, math.cos(-am / 2)])
    # end wall (the face) at x = length
    he.append([0.5 * WALL_T, hw + WALL_T, 0.5 * (drift.height + WALL_T)])
    pos.append([L + 0.5 * WALL_T, 0.0, 0.5 * drift.height])
    orn.append([0, 0, 0, 1])
    n = len(he)
    shape = bc.createCollisionShapeArray([bc.GEOM_BOX] * n, halfExtents=he, collisionFramePositions=pos,
                                         collisionFrameOrientations=orn)
    body = bc.createMultiBody(0, shape, -1, [0, 0, 0], [0, 0, 0, 1])
    bc.changeDynamics(body, -1, lateralFriction=drift.wall_friction, restitution=0.0)
    return body
