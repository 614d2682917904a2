"""Rigid-tool geometry exchanged between the vehicle (which owns the bucket) and the soil
(which feels it), so that neither package imports the other.

Conventions: SI units; quaternions are (x, y, z, w) as in PyBullet; a part's center and
orientation are given in the tool's (bucket link's) own frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@dataclass(frozen=True)
class BoxPart:
    """An oriented box (a plate when one half extent is small) in the tool frame."""
    center: tuple[float, float, float]
    half_extents: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    name: str = ""
    #: optional bevel: a plane (nx, ny, nz, offset) in the part's own frame (unit normal); the
    #: part's points q with n.q > offset are cut off (a sharpened edge: box and half-space)
    clip: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if len(self.center) != 3 or len(self.half_extents) != 3 or len(self.quat) != 4:
            raise ValueError(f"BoxPart '{self.name}': center/half_extents need 3 values, quat 4")
        if self.clip is not None:
            if len(self.clip) != 4 or not all(np.isfinite(self.clip)):
                raise ValueError(f"BoxPart '{self.name}': clip needs 4 finite values (nx, ny, nz, offset), got {self.clip}")
            if abs(float(np.linalg.norm(self.clip[:3])) - 1.0) > 1e-6:
                raise ValueError(f"BoxPart '{self.name}': clip normal must be a unit vector, got {self.clip[:3]}")
        if not all(np.isfinite(self.center)) or not all(np.isfinite(self.quat)):
            raise ValueError(f"BoxPart '{self.name}': non-finite center or quat")
        if not all(h > 0 and np.isfinite(h) for h in self.half_extents):
            raise ValueError(f"BoxPart '{self.name}': half extents must be finite and > 0, got {self.half_extents}")

    def corners(self) -> np.ndarray:
        """(8, 3) corners in the tool frame."""
        s = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
        return np.asarray(self.center) + (s * np.asarray(self.half_extents)) @ quat_to_matrix(self.quat).T


@dataclass(frozen=True)
class ToolGeometry:
    """A rigid tool as convex parts, plus the points whose convex hull is the tool's
    "inside" (for a bucket: the volume that counts as loaded material). Tool frame."""
    parts: tuple[BoxPart, ...]
    hull_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    cutting_edge: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None  # two end points

    def __post_init__(self) -> None:
        if len(self.parts) == 0:
            raise ValueError("ToolGeometry needs at least one part")
