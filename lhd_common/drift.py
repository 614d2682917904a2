"""The mine drift: one geometric definition shared by the soil, the vehicle world and the cameras.

Frame (SI units): z up, x along the drift towards the pile face, y lateral with y = 0 on the
drift's centre line. The drift runs from x = 0 to the face (end wall) at x = `length`.
Cross-section: a flat floor at z = 0, vertical walls at y = ±width/2 up to `wall_height`,
and a circular-arc roof from the wall tops to the crown at z = `height` (the paper's
"9 m wide and 4.5 m tall with a rounded roof"; the wall height of the arch's springing line
is not given in the paper: 3.0 m is our choice, giving a 7.5 m roof radius).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import check_finite, load_config, require


@dataclass(frozen=True)
class DriftGeometry:
    width: float = 9.0            # m, wall to wall [paper]
    height: float = 4.5           # m, floor to roof crown [paper]
    wall_height: float = 3.0      # m, height where the vertical walls meet the roof arch [our choice]
    length: float = 30.0          # m, modelled drift length from x = 0 to the face
    pile_depth: float = 9.0       # m, the muck pile occupies x in [length - pile_depth, length]
    floor_friction: float = 0.8   # Coulomb coefficient, rock on blasted-rock floor [approx]
    wall_friction: float = 0.6    # Coulomb coefficient, rock/steel on drift walls [approx]

    def __post_init__(self) -> None:
        check_finite(self)
        require(self.width > 0, f"drift 'width' must be > 0, got {self.width}")
        require(0 < self.wall_height < self.height,
                f"drift needs 0 < wall_height < height, got {self.wall_height}, {self.height}")
        require(self.height - self.wall_height <= self.width / 2,
                "drift roof rise (height - wall_height) must not exceed width/2 (arc above a semicircle)")
        require(self.length > 0, f"drift 'length' must be > 0, got {self.length}")
        require(0 < self.pile_depth < self.length, f"drift 'pile_depth' must be in (0, length), got {self.pile_depth}")
        require(self.floor_friction >= 0 and self.wall_friction >= 0, "drift friction coefficients must be >= 0")

    # --- derived geometry -------------------------------------------------------------
    @property
    def half_width(self) -> float:
        return 0.5 * self.width

    @property
    def roof_radius(self) -> float:
        """Radius of the roof arc through the wall tops and the crown."""
        a, s = self.half_width, self.height - self.wall_height
        return (a * a + s * s) / (2.0 * s)

    @property
    def roof_center_z(self) -> float:
        return self.height - self.roof_radius

    @property
    def face_x(self) -> float:
        return self.length

    @property
    def pile_start_x(self) -> float:
        return self.length - self.pile_depth

    def roof_z(self, y):
        """Roof height above lateral position y (array-friendly); -inf outside the walls."""
        y = np.asarray(y, dtype=float)
        r, zc = self.roof_radius, self.roof_center_z
        inside = np.abs(y) <= self.half_width
        z = zc + np.sqrt(np.maximum(r * r - y * y, 0.0))
        return np.where(inside, np.maximum(z, self.wall_height), -np.inf)

    def contains(self, x, y, z):
        """True where (x, y, z) lies inside the open drift volume."""
        x, y, z = (np.asarray(v, dtype=float) for v in (x, y, z))
        return (x >= 0) & (x <= self.length) & (z >= 0) & (np.abs(y) <= self.half_width) & (z <= self.roof_z(y))

    def cross_section(self, n_arc: int = 16) -> np.ndarray:
        """(M, 2) closed polyline (y, z) of the cross-section, counter-clockwise seen from +x."""
        hw = self.half_width
        phi0 = math.asin(hw / self.roof_radius)
        arc = [(self.roof_radius * math.sin(p), self.roof_center_z + self.roof_radius * math.cos(p))
               for p in np.linspace(phi0, -phi0, n_arc + 1)]
        pts = [(-hw, 0.0), (hw, 0.0)] + arc + [(-hw, 0.0)]
        return np.array(pts[:-1], dtype=float)

    def mesh(self, n_arc: int = 16, x0: float = 0.0, include_face: bool = True):
        """Triangle mesh of the drift's inner surface: (vertices (V,3), triangles (T,3) int32).

        Normals face into the drift. Floor, walls and roof run from x0 to the face; the end
        wall closes the drift at x = length when include_face.
        """
        cs = self.cross_section(n_arc)
        m = len(cs)
        v0 = np.column_stack([np.full(m, x0), cs])
        v1 = np.column_stack([np.full(m, self.length), cs])
        verts = np.vstack([v0, v1])
        tris = []
        for i in range(m):
            j = (i + 1) % m
            # quad (i, j) between the two rings; winding so normals point inwards
            tris.append((i, m + i, j))
            tris.append((j, m + i, m + j))
        if include_face:
            c = len(verts)
            verts = np.vstack([verts, [[self.length, 0.0, 0.5 * self.height]]])
            for i in range(m):
                j = (i + 1) % m
                tris.append((m + i, c, m + j))
        return verts.astype(np.float64), np.asarray(tris, dtype=np.int32)


def load_drift(source="drift.yaml", overrides=None) -> DriftGeometry:
    """The drift geometry from `configs/drift.yaml` (the single source of truth)."""
    return load_config(DriftGeometry, source, overrides)
