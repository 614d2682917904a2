"""Measurements on a soil state (host side, numpy): mass in a convex hull, surface
heightmap, the pile's edge (toe) line, point-cloud export (.ply)."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def hull_halfspaces(points: np.ndarray) -> np.ndarray:
    """(F, 4) half-space equations a.x + b <= 0 of the convex hull of points (n >= 4, 3D)."""
    from scipy.spatial import ConvexHull, QhullError
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 4:
        raise ValueError(f"convex hull needs (n >= 4, 3) points, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("convex hull points contain NaN/inf")
    try:
        return ConvexHull(pts).equations
    except QhullError as e:
        raise ValueError(f"degenerate convex hull (flat or repeated points): {str(e).splitlines()[0]}") from None


def inside_hull(x: np.ndarray, points: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Boolean mask of rows of x inside the convex hull of points (tol: outward slack, m)."""
    eq = hull_halfspaces(points)
    return np.all(x @ eq[:, :3].T + eq[:, 3] <= tol, axis=1)


def heightmap(x: np.ndarray, x_range, y_range, res: float, particle_radius: float = 0.0,
              empty: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface height (max particle z + particle_radius) on a grid of cells of size res.

    Returns (h (nx, ny), x_centers, y_centers); cells without particles get `empty`."""
    if not (res > 0):
        raise ValueError(f"heightmap: res must be > 0, got {res}")
    x0, x1 = map(float, x_range)
    y0, y1 = map(float, y_range)
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"heightmap: empty range x {x_range}, y {y_range}")
    nx, ny = int(np.ceil((x1 - x0) / res)), int(np.ceil((y1 - y0) / res))
    h = np.full(nx * ny, -np.inf)
    ix = np.floor((x[:, 0] - x0) / res).astype(np.int64)
    iy = np.floor((x[:, 1] - y0) / res).astype(np.int64)
    ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    np.maximum.at(h, ix[ok] * ny + iy[ok], x[ok, 2] + particle_radius)
    h[~np.isfinite(h)] = empty
    return h.reshape(nx, ny), x0 + (np.arange(nx) + 0.5) * res, y0 + (np.arange(ny) + 0.5) * res


def pile_edge(x: np.ndarray, x_range, y_range, res: float, threshold: float = 0.3,
              particle_radius: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The pile's toe line: for each y bin, the smallest x whose surface height is at least
    `threshold` (m) and from which the surface stays above it up to the face (so loose
    spill in front of the pile does not count). NaN where a bin has no pile.

    Returns (y_centers, x_edge). The MPA reward's d = nanmax(x_edge) - nanmin(x_edge)."""
    h, xc, yc = heightmap(x, x_range, y_range, res, particle_radius)
    above = h >= threshold
    edge = np.full(len(yc), np.nan)
    for j in range(len(yc)):
        col = above[:, j]
        if not col[-1]:
            # scan from the face: the last cell may be empty at the wall; use the last filled one
            filled = np.nonzero(col)[0]
            if len(filled) == 0:
                continue
            last = filled[-1]
        else:
            last = len(col) - 1
        i = last
        while i > 0 and col[i - 1]:
            i -= 1
        edge[j] = xc[i] - 0.5 * res
    return yc, edge


def write_ply(path, x: np.ndarray, v: np.ndarray | None = None, stress: np.ndarray | None = None,
              colors: np.ndarray | None = None) -> Path:
    """Binary little-endian PLY point cloud: x y z [red green blue] [vx vy vz] [pressure
    s_xx s_yy s_zz s_xy s_xz s_yz]. Readable by Open3D (xyz, colours) and by numpy."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(x)
    cols = [("x", "f4"), ("y", "f4"), ("z", "f4")]
    data = [x[:, 0], x[:, 1], x[:, 2]]
    if colors is not None:
        c8 = np.clip(np.asarray(colors) * 255.0, 0, 255).astype(np.uint8)
        cols += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
        data += [c8[:, 0], c8[:, 1], c8[:, 2]]
    if v is not None:
        cols += [("vx", "f4"), ("vy", "f4"), ("vz", "f4")]
        data += [v[:, 0], v[:, 1], v[:, 2]]
    if stress is not None:
        s = np.asarray(stress)
        cols += [("pressure", "f4")] + [(f"s_{a}", "f4") for a in ("xx", "yy", "zz", "xy", "xz", "yz")]
        data += [-np.trace(s, axis1=1, axis2=2) / 3.0, s[:, 0, 0], s[:, 1, 1], s[:, 2, 2], s[:, 0, 1], s[:, 0, 2], s[:, 1, 2]]
    arr = np.empty(n, dtype=[(nm, "<" + t if t != "u1" else t) for nm, t in cols])
    for (nm, _), d in zip(cols, data):
        arr[nm] = d
    types = {"f4": "float", "u1": "uchar"}
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n" + \
        "".join(f"property {types[t]} {nm}\n" for nm, t in cols) + "end_header\n"
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(arr.tobytes())
    return path
