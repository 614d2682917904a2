"""Sensors: depth cameras and the 1D lidar by CPU ray casting, and the frame stacker for the scalar observations.

A frame's scene has three parts: the drift's inner surface (`lhd_common.drift`, an Open3D RaycastingScene built
once), the soil surface (a heightmap from soil_mpm: the triangle mesh `heightmap_mesh`) and, for the cameras, the
loader's collision boxes. The env renders with `HeightfieldScene`, which casts the soil and the boxes on the Taichi
runtime (`lhd_taichi.raycast`: no BVH rebuilt every frame); `Scene`, one Open3D scene of all three meshes rebuilt
from scratch (`boxes_mesh` for the boxes), is the reference it is tested against. A depth
pixel is the z-depth along the camera's optical axis, clipped to `max_range` and divided by it
(float32 in [0, 1], or uint8 in [0, 255]); a ray that hits nothing reads as max range.
The lidar casts rays against the drift and the pile only (it measures walls and pile, as in the
paper), so the loader's own bucket never blocks it.

Camera frame: x forward (the optical axis), y left, z up; pose = position + yaw about z, then
pitch about the camera's y axis (pitch > 0 looks down). Modelling shortcut: the soil surface
seen by the cameras is the heightmap (no overhangs), which is what a depth buffer of a pile
mostly sees anyway.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Iterable, Sequence

import numpy as np

from .config import CameraConfig, LidarConfig


DRIFT_N_ARC = 16  # roof arc segments of the drift mesh the sensors see (envs._drift_mesh, SceneCache's prism)


def _o3d():
    import open3d as o3d  # imported lazily: `import lhd_taichi` must stay light
    return o3d


def rot_z(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(pitch: float) -> np.ndarray:
    c, s = math.cos(pitch), math.sin(pitch)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def heightmap_grid(shape, x0: float, y0: float, dx: float, dy: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The float32 grid points (xs (nx,), ys (ny,)) of a heightmap of `shape` (nx, ny): the vertices' x and y of
    `heightmap_mesh` and of the heightfield scene (one expression, so both see the same surface)."""
    dy = dx if dy is None else dy
    nx, ny = shape
    return x0 + dx * np.arange(nx, dtype=np.float32), y0 + dy * np.arange(ny, dtype=np.float32)


def heightmap_mesh(heights: np.ndarray, x0: float, y0: float, dx: float, dy: float | None = None,
                   floor_eps: float = -1.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of a heightmap surface: heights (nx, ny) at cell centres x0 + i*dx, y0 + j*dy.

    Returns (vertices (nx*ny, 3) float32, triangles (2*(nx-1)*(ny-1), 3) uint32), normals up.
    Quads whose four corners all lie at or below floor_eps are dropped (they coincide with the
    drift floor); the default keeps all.
    """
    h = np.asarray(heights, dtype=np.float32)
    if h.ndim != 2 or min(h.shape) < 2:
        raise ValueError(f"heightmap_mesh: heights must be (nx, ny) with nx, ny >= 2, got {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("heightmap_mesh: heights contain NaN/inf")
    xs, ys = heightmap_grid(h.shape, x0, y0, dx, dy)
    nx, ny = h.shape
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    verts = np.stack([X.ravel(), Y.ravel(), h.ravel()], axis=1).astype(np.float32)
    idx = np.arange(nx * ny, dtype=np.uint32).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    if floor_eps > 0:
        keep = ~((h[:-1, :-1] <= floor_eps) & (h[1:, :-1] <= floor_eps) & (h[1:, 1:] <= floor_eps)
                 & (h[:-1, 1:] <= floor_eps)).ravel()
        a, b, c, d = a[keep], b[keep], c[keep], d[keep]
    # (a, b, c) with a->b along +x and b->c along +y gives an upward normal
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]).astype(np.uint32)
    return verts, tris


_BOX_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=np.float64)
_BOX_TRIS = np.array([  # corners index = 4*i + 2*j + k with i, j, k in {0, 1}
    [0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],   # x-, x+
    [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],   # y-, y+
    [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3],   # z-, z+
], dtype=np.uint32)


def boxes_mesh(boxes: Iterable[tuple[np.ndarray, np.ndarray, np.ndarray]],
               exclude_point: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of oriented boxes given as (center (3,), rotation (3,3), half_extents (3,)) in world.

    A box that contains `exclude_point` (a camera inside the cab) is left out.
    """
    vs, ts = [], []
    n = 0
    for c, R, he in boxes:
        c, R, he = np.asarray(c, float), np.asarray(R, float), np.asarray(he, float)
        if exclude_point is not None:
            local = R.T @ (np.asarray(exclude_point, float) - c)
            if np.all(np.abs(local) <= he):
                continue
        vs.append(c + (_BOX_CORNERS * he) @ R.T)
        ts.append(_BOX_TRIS + n)
        n += 8
    if not vs:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint32)
    return np.concatenate(vs).astype(np.float32), np.concatenate(ts).astype(np.uint32)


class Scene:
    """One frame's ray-casting scene: static drift + soil surface (+ vehicle boxes for cameras)."""

    def __init__(self, drift_mesh: tuple[np.ndarray, np.ndarray], soil_mesh: tuple[np.ndarray, np.ndarray] | None,
                 vehicle_mesh: tuple[np.ndarray, np.ndarray] | None = None):
        o3d = _o3d()
        self._o3d = o3d
        self.terrain = o3d.t.geometry.RaycastingScene()
        self._add(self.terrain, drift_mesh)
        if soil_mesh is not None:
            self._add(self.terrain, soil_mesh)
        self.full = self.terrain
        if vehicle_mesh is not None and len(vehicle_mesh[1]) > 0:
            self.full = o3d.t.geometry.RaycastingScene()
            self._add(self.full, drift_mesh)
            if soil_mesh is not None:
                self._add(self.full, soil_mesh)
            self._add(self.full, vehicle_mesh)

    def _add(self, scene, mesh):
        v, t = mesh
        if len(t) == 0:
            return
        o3d = self._o3d
        scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(v, dtype=np.float32)),
                            o3d.core.Tensor(np.ascontiguousarray(t, dtype=np.uint32)))

    def cast(self, origins: np.ndarray, dirs: np.ndarray, with_vehicle: bool = True) -> np.ndarray:
        """t_hit for rays (..., 3); inf where nothing is hit."""
        o3d = self._o3d
        shape = origins.shape[:-1]
        rays = np.concatenate([origins.reshape(-1, 3), dirs.reshape(-1, 3)], axis=1).astype(np.float32)
        scene = self.full if with_vehicle else self.terrain
        out = scene.cast_rays(o3d.core.Tensor(rays))
        return out["t_hit"].numpy().reshape(shape)


def build_raycasting_scene(*meshes: tuple[np.ndarray, np.ndarray] | None):
    """An Open3D RaycastingScene of the given meshes (None or empty ones skipped), its BVH
    committed now (Open3D builds it lazily at the first cast) so that the build is paid here."""
    o3d = _o3d()
    sc = o3d.t.geometry.RaycastingScene()
    n = 0
    for m in meshes:
        if m is None or len(m[1]) == 0:
            continue
        v, t = m
        sc.add_triangles(o3d.core.Tensor(np.ascontiguousarray(v, dtype=np.float32)),
                         o3d.core.Tensor(np.ascontiguousarray(t, dtype=np.uint32)))
        n += 1
    if n == 0:
        return None
    sc.cast_rays(o3d.core.Tensor(np.array([[0, 0, 0, 0, 0, 1]], dtype=np.float32)))  # commit the BVH
    return sc


class HeightfieldScene:
    """A frame's scene (same `cast` as `Scene`, the same hits up to float32 rounding), cast on the Taichi runtime
    by `raycast.HeightfieldCaster`: the soil surface as the heightfield itself (`raycast.Heightfield`), the vehicle
    as boxes (`raycast.boxes_array`) and the drift as a convex prism (`raycast.DriftPrism`) for rays from inside
    it, as cameras and lidar are; rays from elsewhere meet the drift's Open3D layer (built once). Nothing is
    rebuilt when the surface or the machine moves. The nearest hit over the parts is the nearest hit over their
    union, so it renders what `Scene` renders."""

    def __init__(self, cache: "SceneCache", surface, boxes: np.ndarray | None = None):
        self.cache, self.surface, self.boxes = cache, surface, boxes

    def cast(self, origins: np.ndarray, dirs: np.ndarray, with_vehicle: bool = True) -> np.ndarray:
        c = self.cache
        boxes = self.boxes if with_vehicle else None
        if c.prism is not None and c.prism.contains(origins):
            return c.caster.cast(origins, dirs, self.surface, boxes, c.prism)
        t = c.caster.cast(origins, dirs, self.surface, boxes)
        rays = np.concatenate([origins.reshape(-1, 3), dirs.reshape(-1, 3)], axis=1).astype(np.float32)
        td = c.drift_layer().cast_rays(_o3d().core.Tensor(rays))["t_hit"].numpy().reshape(t.shape)
        return np.minimum(t, td, out=t)


class SceneCache:
    """Builds each control step's `HeightfieldScene` for one env: the heightfield's grid points once per grid
    (`heightmap_grid`); the drift's prism once (given the `DriftGeometry` the mesh came from) and its Open3D layer
    when a ray first starts outside the prism."""

    def __init__(self, drift_mesh: tuple[np.ndarray, np.ndarray], drift=None, n_arc: int = DRIFT_N_ARC):
        from .raycast import DriftPrism, HeightfieldCaster
        self.drift_mesh = drift_mesh
        self.prism = None if drift is None else DriftPrism(drift, n_arc)
        self.caster = HeightfieldCaster()
        self._drift = None
        self._grid_key = None
        self._grid = None

    def drift_layer(self):
        if self._drift is None:
            self._drift = build_raycasting_scene(self.drift_mesh)
        return self._drift

    def scene(self, heightmap, boxes: np.ndarray | None = None) -> HeightfieldScene:
        """`heightmap` = (h (nx, ny), x0, y0, dx) as `heightmap_mesh` takes it; `boxes` from `raycast.boxes_array`."""
        from .raycast import Heightfield
        h, x0, y0, dx = heightmap
        key = (np.shape(h), float(x0), float(y0), float(dx))
        if key != self._grid_key:
            self._grid_key, self._grid = key, heightmap_grid(np.shape(h), x0, y0, dx)
        return HeightfieldScene(self, Heightfield(h, *self._grid), boxes)


class DepthCamera:
    """Pinhole depth camera; `render(scene, base_pos, base_yaw)` returns a (1, H, W) image."""

    def __init__(self, cfg: CameraConfig, dtype: str = "float32"):
        self.cfg = cfg
        self.dtype = dtype
        W, H = cfg.width, cfg.height
        f = (W / 2.0) / math.tan(math.radians(cfg.hfov_deg) / 2.0)
        u = np.arange(W) + 0.5 - W / 2.0
        v = np.arange(H) + 0.5 - H / 2.0
        U, V = np.meshgrid(u, v)  # (H, W)
        # forward component 1 => t_hit is the z-depth along the optical axis
        self._dirs_cam = np.stack([np.ones_like(U), -U / f, -V / f], axis=-1)

    def pose(self, base_pos=(0.0, 0.0, 0.0), base_yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """World position and rotation of the camera mounted at cfg's pose on a base (x, y, z, yaw)."""
        Rb = rot_z(base_yaw)
        pos = np.asarray(base_pos, float) + Rb @ np.asarray(self.cfg.position, float)
        R = Rb @ rot_z(math.radians(self.cfg.yaw_deg)) @ rot_y(math.radians(self.cfg.pitch_deg))
        return pos, R

    def render(self, scene: Scene, base_pos=(0.0, 0.0, 0.0), base_yaw: float = 0.0) -> np.ndarray:
        pos, R = self.pose(base_pos, base_yaw)
        dirs = self._dirs_cam @ R.T
        origins = np.broadcast_to(pos, dirs.shape)
        t = scene.cast(origins, dirs, with_vehicle=self.cfg.include_vehicle)
        return self.encode(t)

    def encode(self, t: np.ndarray) -> np.ndarray:
        d = np.minimum(np.nan_to_num(t, nan=np.inf, posinf=np.inf), self.cfg.max_range) / self.cfg.max_range
        d = d[None].astype(np.float32)
        if self.dtype == "uint8":
            return np.round(d * 255.0).astype(np.uint8)
        return d

    @property
    def shape(self) -> tuple[int, int, int]:
        return (1, self.cfg.height, self.cfg.width)


class Lidar:
    """Horizontal 1D lidar on the front frame; ranges [m], max_range where nothing is hit."""

    def __init__(self, cfg: LidarConfig):
        self.cfg = cfg
        a = np.radians(np.asarray(cfg.angles_deg, float))
        self._dirs = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)

    def scan(self, scene: Scene, base_pos=(0.0, 0.0, 0.0), base_yaw: float = 0.0) -> np.ndarray:
        Rb = rot_z(base_yaw)
        pos = np.asarray(base_pos, float) + Rb @ np.asarray(self.cfg.position, float)
        dirs = self._dirs @ Rb.T
        t = scene.cast(np.broadcast_to(pos, dirs.shape), dirs, with_vehicle=False)
        return np.minimum(np.nan_to_num(t, nan=np.inf), self.cfg.max_range).astype(np.float32)

    def scan_rays(self, scene: Scene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Ranges along given rays (unit directions), e.g. the vehicle's `lidar_rays()`."""
        o, d = np.asarray(origins, float), np.asarray(dirs, float)
        if o.shape != (self.n, 3) or d.shape != (self.n, 3):
            raise ValueError(f"lidar: expected {self.n} rays, got origins {o.shape}, dirs {d.shape}")
        t = scene.cast(o, d, with_vehicle=False)
        return np.minimum(np.nan_to_num(t, nan=np.inf), self.cfg.max_range).astype(np.float32)

    @property
    def n(self) -> int:
        return len(self.cfg.angles_deg)


class FrameStacker:
    """Keeps the last k per-step vectors; `stacked()` is oldest-first, (k * n,) float32.

    After `reset(x)` all k slots hold x (the paper's stacked observations at the first step).
    """

    def __init__(self, k: int, n: int):
        if k < 1 or n < 1:
            raise ValueError(f"FrameStacker needs k >= 1 and n >= 1, got k={k}, n={n}")
        self.k, self.n = k, n
        self._buf: deque[np.ndarray] = deque(maxlen=k)

    def reset(self, x: Sequence[float]) -> np.ndarray:
        x = self._check(x)
        self._buf.clear()
        for _ in range(self.k):
            self._buf.append(x.copy())
        return self.stacked()

    def push(self, x: Sequence[float]) -> np.ndarray:
        if not self._buf:
            return self.reset(x)
        self._buf.append(self._check(x))
        return self.stacked()

    def stacked(self) -> np.ndarray:
        return np.concatenate(list(self._buf)).astype(np.float32)

    def _check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=np.float32).reshape(-1)
        if x.shape[0] != self.n:
            raise ValueError(f"FrameStacker: expected {self.n} values, got {x.shape[0]}")
        return x
