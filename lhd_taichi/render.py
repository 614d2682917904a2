"""Pictures of the loading: an Open3D offscreen rendering (matplotlib when the offscreen
renderer cannot start: no Vulkan/EGL; `FrameRenderer.backend` says which one is used).

A frame (`FrameRenderer.render_frame`, the dicts of `lhd_taichi.recording.snapshot` /
`Recording.frames`) shows
- the drift as a shaded rock surface: floor, the far wall, the far half of the roof and the
  face; the wall and roof on the camera's side are left out, so nothing is drawn across the loader;
- the loader as lit meshes: frames and boom (yellow), bucket plates (steel), wheels as cylinders;
- the soil particles coloured by a field (`height`, `speed`, `pressure`, `plastic` = mobilised
  Mohr-Coulomb strength, `state` = active/settling/asleep/failed) and shaded by the pile's surface
  (light from the heightmap's normal, darker with depth below the surface), with a colour legend;
- the bucket's contents as larger points;
- a camera that follows the bucket (`camera="follow"`) or a fixed view of the pile (`"fixed"`);
- an overlay: time, mass in the bucket, fill fraction, the four actions (throttle, steer, lift,
  tilt) as bars; beside the view the MA's on-board and the MPA's drift-camera depth images.

Also: `depth_png` (depth images as PNG) and `write_mp4` (PNG frames to MP4 with the ffmpeg
that imageio-ffmpeg ships, or a system one), `Mp4Writer` (frames straight to MP4).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from .recording import FIELD_UNITS, FIELDS, check_field

CAMERAS = ("follow", "fixed")
# colour-scale ranges per field (fixed, so a video's colours mean the same in every frame)
FIELD_RANGE = {"height": (0.0, 3.5), "speed": (0.0, 2.0), "pressure": (0.0, 150.0), "plastic": (0.0, 1.0),
               "state": (0.0, 3.0)}
STATE_COLORS = np.array([[0.90, 0.62, 0.25], [0.95, 0.85, 0.35], [0.35, 0.45, 0.65], [0.9, 0.1, 0.1]])
STATE_NAMES = ("active", "settling", "asleep", "failed")
PANEL_W = 280


def _height_colors(z: np.ndarray, zmax: float = 3.5) -> np.ndarray:
    t = np.clip(z / zmax, 0, 1)[:, None]
    lo, hi = np.array([0.35, 0.27, 0.20]), np.array([0.85, 0.75, 0.60])
    return lo * (1 - t) + hi * t


def _cmap(name: str):
    import matplotlib
    return matplotlib.colormaps[name]


def field_values(frame: dict, field: str) -> np.ndarray:
    check_field(field)
    if field == "height":
        return np.asarray(frame["px"], float)[:, 2]
    if field == "pressure":
        return np.asarray(frame["pressure"], float) / 1e3  # kPa
    return np.asarray(frame[field], float)


def field_colors(frame: dict, field: str) -> np.ndarray:
    """(n, 3) colours of the frame's particles for a field (fixed ranges of FIELD_RANGE)."""
    v = field_values(frame, field)
    if field == "state":
        return STATE_COLORS[np.clip(v.astype(int), 0, 3)]
    lo, hi = FIELD_RANGE[field]
    t = np.clip((v - lo) / (hi - lo), 0, 1)
    if field == "height":
        return _height_colors(v, hi)
    return _cmap({"speed": "plasma", "pressure": "viridis", "plastic": "inferno"}[field])(0.08 + 0.92 * t)[:, :3]


def surface_shading(x: np.ndarray, light=(-0.35, -0.45, 0.82), cell: float = 0.25) -> np.ndarray:
    """(n,) brightness of particles from the pile's surface: Lambert term of the heightmap
    normal of their column times a darkening with depth below the column's top."""
    if len(x) == 0:
        return np.zeros(0)
    x0, y0 = x[:, 0].min(), x[:, 1].min()
    ix = ((x[:, 0] - x0) / cell).astype(int)
    iy = ((x[:, 1] - y0) / cell).astype(int)
    h = np.zeros((ix.max() + 1, iy.max() + 1))
    np.maximum.at(h, (ix, iy), x[:, 2])
    gx, gy = np.gradient(h, cell) if min(h.shape) > 1 else (np.zeros_like(h), np.zeros_like(h))
    n = np.stack([-gx, -gy, np.ones_like(h)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    lam = np.clip(n @ (np.asarray(light) / np.linalg.norm(light)), 0, 1)[ix, iy]
    depth = h[ix, iy] - x[:, 2]
    return (0.45 + 0.55 * lam) * (0.5 + 0.5 * np.exp(-depth / 0.5))


LIGHT = np.array([-0.35, -0.45, 0.82]) / np.linalg.norm([-0.35, -0.45, 0.82])  # towards the sun
VEHICLE_COLORS = {"frame": (0.95, 0.70, 0.12), "bucket": (0.46, 0.46, 0.50), "wheel": (0.10, 0.10, 0.11)}


def _bake(albedo: np.ndarray, normals: np.ndarray, spec: bool = False) -> np.ndarray:
    """Vertex colours lit by a sun (LIGHT) and a sky: albedo * (ambient + diffuse), with a
    little view-independent sheen for metal."""
    nl = normals @ LIGHT
    sky = 0.5 + 0.5 * normals[:, 2]
    shade = 0.28 + 0.22 * sky + 0.62 * np.clip(nl, 0, 1) + 0.12 * np.clip(-nl, 0, 1)
    out = albedo * shade[:, None]
    if spec:
        out += 0.25 * np.clip(nl, 0, 1)[:, None] ** 8
    return np.clip(out, 0, 1)


def _drift_panels(drift, x0: float = 5.0, step: float = 1.0):
    """The drift surfaces that do not stand between a camera on the -y side and the loader:
    (vertices, normals facing into the drift, triangles wound the same way, colours)."""
    rng = np.random.default_rng(1)
    V, N, T = [], [], []

    def grid(P, n):  # P (a, b, 3) vertex grid, n (a, b, 3) normals
        a, b = P.shape[:2]
        base = sum(len(v) for v in V)
        V.append(P.reshape(-1, 3)); N.append(n.reshape(-1, 3))
        idx = np.arange(a * b).reshape(a, b) + base
        q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
        tri = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
        T.append(tri)

    L, hw, wh = drift.length, drift.half_width, drift.wall_height
    xs = np.arange(x0, L + 1e-9, step)
    ys = np.linspace(-hw, hw, int(np.ceil(2 * hw / step)) + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    grid(np.stack([X, Y, np.zeros_like(X)], -1), np.broadcast_to([0, 0, 1.0], X.shape + (3,)))
    zs = np.linspace(0, wh, int(np.ceil(wh / step)) + 1)
    X, Z = np.meshgrid(xs, zs, indexing="ij")
    grid(np.stack([X, np.full_like(X, hw), Z], -1), np.broadcast_to([0, -1.0, 0], X.shape + (3,)))
    # the far half of the roof arch (y > 0)
    cs = drift.cross_section(24)
    arc = np.array([p for p in cs if p[1] >= wh - 1e-6 and p[0] >= -1e-6])
    arc = arc[np.argsort(-arc[:, 0])]
    if len(arc) >= 2:
        X, I = np.meshgrid(xs, np.arange(len(arc)), indexing="ij")
        P = np.stack([X, arc[I, 0], arc[I, 1]], -1)
        c = np.array([0.0, drift.roof_center_z]) if hasattr(drift, "roof_center_z") else np.array([0.0, wh])
        nyz = c - arc
        nyz /= np.linalg.norm(nyz, axis=1, keepdims=True)
        n = np.stack([np.zeros_like(X, dtype=float), nyz[I, 0], nyz[I, 1]], -1)
        grid(P, n)
    # the face (x = L): a fan over the cross-section
    ring = np.column_stack([np.full(len(cs), L), cs])
    base = sum(len(v) for v in V)
    V.append(np.vstack([ring, [[L, 0.0, 0.5 * drift.height]]]))
    N.append(np.tile([-1.0, 0, 0], (len(ring) + 1, 1)))
    m = len(ring)
    fan = np.array([[base + i, base + m, base + (i + 1) % m] for i in range(m)])
    T.append(fan)
    V, N, T = np.vstack(V), np.vstack(N), np.vstack(T)
    # wind every triangle so that its normal faces into the drift (Open3D computes the vertex
    # normals from the winding; setting them explicitly hung Filament's llvmpipe backend here)
    tn = np.cross(V[T[:, 1]] - V[T[:, 0]], V[T[:, 2]] - V[T[:, 0]])
    flip = np.einsum("ij,ij->i", tn, N[T].mean(axis=1)) < 0
    T[flip] = T[flip][:, ::-1]
    grey = 0.40 + 0.04 * rng.standard_normal(len(V))
    col = np.clip(np.column_stack([grey * 1.02, grey * 0.97, grey * 0.92]), 0.15, 0.7)
    col[V[:, 2] < 1e-6] *= np.array([0.85, 0.80, 0.72])  # the floor a little browner
    return V, N, T.astype(np.int32), col


def _composite(view: np.ndarray, frame: dict | None, field: str, title: str, mpa_depth, capacity: float,
               panel: bool) -> np.ndarray:
    """The 3D view with the overlay (text, action bars, legend) and the depth-image panel."""
    from PIL import Image, ImageDraw, ImageFont
    H, W = view.shape[:2]
    img = Image.new("RGB", (W + (PANEL_W if panel else 0), H), (18, 18, 22))
    img.paste(Image.fromarray(view), (0, 0))
    dr = ImageDraw.Draw(img, "RGBA")
    f14 = ImageFont.load_default(size=14)
    f12 = ImageFont.load_default(size=12)
    if title:
        dr.text((10, 8), title, fill=(235, 235, 235), font=f14)
    if frame is not None:
        # ---- overlay: time, mass, fill, actions
        box = (10, 30, 230, 170)
        dr.rectangle(box, fill=(0, 0, 0, 150))
        dr.text((18, 36), f"t = {frame['t']:6.2f} s", fill=(255, 255, 255), font=f14)
        dr.text((18, 56), f"bucket {frame['mass'] / 1e3:5.2f} t   fill {100 * frame['fill']:5.1f} %",
                fill=(255, 255, 255), font=f14)
        fx = max(0.0, min(1.0, frame["fill"]))
        dr.rectangle((18, 76, 222, 84), outline=(200, 200, 200))
        dr.rectangle((18, 76, 18 + int(204 * fx), 84), fill=(230, 160, 60))
        a = np.asarray(frame.get("actions", np.zeros(4)), float)
        for j, name in enumerate(("throttle", "steer", "lift", "tilt")):
            y = 92 + 18 * j
            dr.text((18, y), f"{name:<8}", fill=(220, 220, 220), font=f12)
            x0, x1, xc = 90, 222, 156
            dr.rectangle((x0, y + 3, x1, y + 12), outline=(120, 120, 120))
            v = float(np.clip(a[j], -1, 1)) if j < len(a) else 0.0
            xe = xc + int(66 * v)
            dr.rectangle((min(xc, xe), y + 4, max(xc, xe), y + 11), fill=(90, 170, 250) if v >= 0 else (250, 110, 90))
            dr.line((xc, y + 2, xc, y + 13), fill=(230, 230, 230))
        # ---- legend
        _legend(dr, field, W - 200, H - 56, f12)
    if panel:
        px = W + 12
        dr.text((px, 10), "MA on-board depth", fill=(230, 230, 230), font=f12)
        y = 28
        if frame is not None and frame.get("ma_depth") is not None:
            y = _paste_depth(img, frame["ma_depth"], px, y, PANEL_W - 24) + 14
        else:
            dr.text((px, y), "(none)", fill=(150, 150, 150), font=f12); y += 30
        dr.text((px, y), "MPA drift camera (before loading)", fill=(230, 230, 230), font=f12)
        y += 18
        if mpa_depth is not None:
            y = _paste_depth(img, mpa_depth, px, y, PANEL_W - 24) + 8
        else:
            dr.text((px, y), "(none)", fill=(150, 150, 150), font=f12)
        dr.text((px, H - 22), "depth: near = bright", fill=(150, 150, 150), font=f12)
    return np.asarray(img)


def _paste_depth(img, depth, x: int, y: int, width: int) -> int:
    from PIL import Image
    d = np.asarray(depth)
    d = d[0] if d.ndim == 3 else d
    d = d.astype(np.float32) / 255.0 if d.dtype == np.uint8 else d.astype(np.float32)
    g = (255 * (1.0 - np.clip(d, 0, 1))).astype(np.uint8)
    h = max(1, int(round(width * g.shape[0] / g.shape[1])))
    im = Image.fromarray(g).resize((width, h), Image.NEAREST).convert("RGB")
    img.paste(im, (x, y))
    return y + h


def _legend(dr, field: str, x: int, y: int, font) -> None:
    dr.rectangle((x - 8, y - 22, x + 192, y + 44), fill=(0, 0, 0, 150))
    unit = FIELD_UNITS[field]
    dr.text((x, y - 18), f"colour: {field}" + (f" [{unit}]" if unit else ""), fill=(240, 240, 240), font=font)
    if field == "state":
        for j, nm in enumerate(STATE_NAMES):
            c = tuple(int(255 * v) for v in STATE_COLORS[j])
            xx = x + 47 * j
            dr.rectangle((xx, y, xx + 12, y + 12), fill=c)
            dr.text((xx, y + 16), nm[:6], fill=(220, 220, 220), font=font)
        return
    lo, hi = FIELD_RANGE[field]
    vals = np.linspace(lo, hi, 180)
    cols = field_colors({"px": np.column_stack([np.zeros((180, 2)), vals]), "speed": vals, "plastic": vals,
                         "pressure": vals * 1e3, "state": vals}, field)
    for j, c in enumerate(cols):
        dr.line((x + j, y, x + j, y + 14), fill=tuple(int(255 * v) for v in c))
    for v, xx in ((lo, x), (0.5 * (lo + hi), x + 90), (hi, x + 180)):
        s = f"{v:g}"
        dr.text((xx - 3 * len(s), y + 18), s, fill=(220, 220, 220), font=font)


def materials(o3d) -> dict:
    """The renderer's materials (all unlit: shading is baked into vertex colours, `_bake`)."""
    R = o3d.visualization.rendering
    m_mesh = R.MaterialRecord(); m_mesh.shader = "defaultUnlit"
    m_pts = R.MaterialRecord(); m_pts.shader = "defaultUnlit"; m_pts.point_size = 3.0
    m_load = R.MaterialRecord(); m_load.shader = "defaultUnlit"; m_load.point_size = 5.0
    return {"mesh": m_mesh, "pts": m_pts, "load": m_load}


def drift_mesh(o3d, drift):
    """The shaded drift surface (Open3D TriangleMesh with baked vertex colours)."""
    V, N, T, C = _drift_panels(drift)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(T))
    mesh.compute_vertex_normals()
    mesh.vertex_colors = o3d.utility.Vector3dVector(_bake(C, np.asarray(mesh.vertex_normals)))
    return mesh


def _part_group(kind: str) -> str:
    return "wheel" if kind == "wheel" else ("bucket" if kind == "bucket" else "frame")


def part_mesh(o3d, he, kind: str):
    """One loader part in its own frame (centred at the origin): a box of half extents `he`, or
    for a wheel a cylinder with its axle along y."""
    he = np.asarray(he, float)
    if kind == "wheel":
        m = o3d.geometry.TriangleMesh.create_cylinder(radius=float(he[0]), height=float(2 * he[1]), resolution=28)
        m.rotate(np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), center=np.zeros(3))  # axis z -> y
    else:
        m = o3d.geometry.TriangleMesh.create_box(*(2 * he))
        m.translate(-he)
    return m


def vehicle_meshes(o3d, boxes, kinds) -> dict:
    """The loader as meshes grouped by kind ('frame', 'bucket', 'wheel'), shading baked in."""
    groups = {"frame": o3d.geometry.TriangleMesh(), "bucket": o3d.geometry.TriangleMesh(),
              "wheel": o3d.geometry.TriangleMesh()}
    for j, (c, Rm, he) in enumerate(boxes):
        kind = kinds[j] if kinds and j < len(kinds) else "frame"
        m = part_mesh(o3d, he, kind)
        m.rotate(np.asarray(Rm, float), center=np.zeros(3))
        m.translate(np.asarray(c, float))
        groups[_part_group(kind)] += m
    for g, m in groups.items():
        m.compute_vertex_normals()
        n = np.asarray(m.vertex_normals)
        m.vertex_colors = o3d.utility.Vector3dVector(_bake(np.tile(VEHICLE_COLORS[g], (len(n), 1)), n,
                                                           spec=g == "bucket"))
    return groups


def frame_colors(frame: dict, field: str) -> np.ndarray:
    """Field colours times the surface shading (particles outside the bucket)."""
    x = np.asarray(frame["px"], float)
    if not len(x):
        return np.zeros((0, 3))
    col = field_colors(frame, field)
    inb = np.asarray(frame.get("in_bucket", np.zeros(len(x), bool)), bool)
    shade = np.ones(len(x))
    shade[~inb] = surface_shading(x[~inb])
    return np.clip(col * shade[:, None], 0, 1)


SCENE_NAMES = ("soil", "load", "v_frame", "v_bucket", "v_wheel")


def update_scene(o3d, sc, frame: dict, field: str, mats: dict) -> None:
    """Replace the frame-dependent geometry (particles, bucket contents, loader) of an
    Open3DScene `sc` (offscreen renderer or the viewer's widget)."""
    x = np.asarray(frame["px"], float)
    col = frame_colors(frame, field)
    inb = np.asarray(frame.get("in_bucket", np.zeros(len(x), bool)), bool)
    for name in SCENE_NAMES:
        if sc.has_geometry(name):
            sc.remove_geometry(name)
    for name, sel, mat in (("soil", ~inb, mats["pts"]), ("load", inb, mats["load"])):
        if sel.any():
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x[sel]))
            pc.colors = o3d.utility.Vector3dVector(col[sel])
            sc.add_geometry(name, pc, mat)
    boxes = list(zip(frame["box_c"], frame["box_R"], frame["box_he"]))
    if boxes:
        g = vehicle_meshes(o3d, boxes, frame.get("box_kind"))
        for key in ("frame", "bucket", "wheel"):
            if len(g[key].vertices):
                sc.add_geometry(f"v_{key}", g[key], mats["mesh"])


class LiveScene:
    """The frame-dependent geometry of an offscreen Open3DScene: the particles (outside / inside
    the bucket) as two point clouds and the loader as three meshes (frames and boom, bucket,
    wheels), all re-made each frame. One mesh per loader part moved by set_geometry_transform
    was tried: 20 renderables made a frame cost 1.8 s of CPU instead of 0.2 s on llvmpipe.
    *Overwriting fixed-capacity clouds in place (`Scene.update_geometry`, 15-22 Dec) was dropped
    on 23 Dec:* on llvmpipe the soil's cloud vanished from the second frame on (or came out as a
    black cloud), so `make demo` showed an empty drift around the bucket
    (`tests/env/test_recording_viewer.py` now compares a frame rendered after others with the same
    frame rendered first). In a process without Taichi, re-creating the clouds costs about what
    the in-place update did (docs/viewer.md). `update_scene` re-makes the viewer's geometry the same way,
    but with legacy clouds, measured slower per frame (docs/viewer.md)."""

    def __init__(self, o3d, sc, mats: dict):
        self.o3d, self.sc, self.mats = o3d, sc, mats

    def _points(self, name: str, x: np.ndarray, col: np.ndarray, mat) -> None:
        o3d, sc = self.o3d, self.sc
        if sc.has_geometry(name):
            sc.remove_geometry(name)
        if not len(x):
            return
        pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(x, np.float32)))
        pc.point.colors = o3d.core.Tensor(np.ascontiguousarray(col, np.float32))
        sc.add_geometry(name, pc, mat)

    def update(self, frame: dict, field: str) -> None:
        x = np.asarray(frame["px"], np.float32)
        col = frame_colors(frame, field).astype(np.float32)
        inb = np.asarray(frame.get("in_bucket", np.zeros(len(x), bool)), bool)
        self._points("soil", x[~inb], col[~inb], self.mats["pts"])
        self._points("load", x[inb], col[inb], self.mats["load"])
        for key in ("frame", "bucket", "wheel"):
            if self.sc.has_geometry(f"v_{key}"):
                self.sc.remove_geometry(f"v_{key}")
        boxes = list(zip(frame["box_c"], frame["box_R"], frame["box_he"]))
        if boxes:
            g = vehicle_meshes(self.o3d, boxes, frame.get("box_kind"))
            for key in ("frame", "bucket", "wheel"):
                if len(g[key].vertices):
                    self.sc.add_geometry(f"v_{key}", g[key], self.mats["mesh"])


FIXED_VIEW = (55.0, (22.0, 0.0, 1.0), (8.0, -7.5, 7.5))


def follow_view(target, prev_eye=None):
    """(fov, look-at, eye) of the camera following the bucket at `target` (smoothed with prev_eye)."""
    t = np.asarray(target, float)
    look = np.array([t[0] + 2.5, 0.5 * t[1], max(t[2] - 0.3, 0.8)])
    eye = look + np.array([-4.5, -12.5, 8.0])
    if prev_eye is not None:
        eye = 0.6 * np.asarray(prev_eye) + 0.4 * eye
    return 50.0, look, eye


class FrameRenderer:
    def __init__(self, drift, width: int = 960, height: int = 540, backend: str = "auto", field: str = "height",
                 camera: str = "follow", panel: bool = True):
        check_field(field)
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera '{camera}' (known: {', '.join(CAMERAS)})")
        self.drift = drift
        self.width, self.height = int(width), int(height)
        self.field, self.camera, self.panel = field, camera, bool(panel)
        self.backend = None
        self.error = None
        self._eye = None
        if backend in ("auto", "open3d"):
            try:
                self._init_o3d()
                self.backend = "open3d"
            except Exception as e:  # headless machine without a usable renderer
                self.error = f"{type(e).__name__}: {e}"
                if backend == "open3d":
                    raise
        if self.backend is None:
            import matplotlib
            matplotlib.use("Agg")
            self.backend = "matplotlib"

    # --- open3d --------------------------------------------------------------------
    def _init_o3d(self):
        import open3d as o3d
        self.o3d = o3d
        R = o3d.visualization.rendering
        self.r = R.OffscreenRenderer(self.width, self.height)
        self.r.scene.set_background([0.07, 0.07, 0.09, 1.0])
        view = self.r.scene.view
        view.set_post_processing(False)  # the baked vertex colours as they are (no tone mapping)
        # Shading is baked into vertex colours (Lambert + sky, `_bake`) and drawn with the unlit shader:
        # Filament's lit shaders with shadows on llvmpipe (Vulkan on the CPU) took minutes or hung per frame here.
        # With unlit materials the sun's shadow map (on by default: a depth pass over every particle),
        # the lights and anti-aliasing only cost time.
        view.set_shadowing(False)
        view.set_ambient_occlusion(False)
        view.set_antialiasing(False)
        self.r.scene.scene.enable_sun_light(False)
        self.r.scene.scene.enable_indirect_light(False)
        self.mats = materials(o3d)
        self.r.scene.add_geometry("drift", drift_mesh(o3d, self.drift), self.mats["mesh"])
        self.live = LiveScene(o3d, self.r.scene, self.mats)
        self._set_camera(None)
        self.r.render_to_image()  # warm-up frame (the first one takes 1-2 s)

    def _set_camera(self, target):
        if self.camera == "fixed" or target is None:
            fov, look, eye = FIXED_VIEW
        else:
            fov, look, eye = follow_view(target, self._eye)
            self._eye = eye
        self.r.setup_camera(fov, list(look), list(eye), [0.0, 0.0, 1.0])
        return eye

    def skip_frame(self, frame: dict) -> None:
        """Advance the follow camera over a frame without rendering it (a resumed job's frames then look as an
        uninterrupted run's: the camera's eye is smoothed from frame to frame)."""
        if self.camera != "fixed" and frame.get("bucket_pos") is not None:
            self._eye = follow_view(frame["bucket_pos"], self._eye)[2]

    def render(self, particles: np.ndarray, boxes, title: str = "") -> np.ndarray:
        """The 3D view only (H, W, 3) uint8 of particles (n, 3) coloured by height and the boxes."""
        p = np.asarray(particles, np.float32)
        frame = {"px": p, "in_bucket": np.zeros(len(p), bool), "box_c": [b[0] for b in boxes],
                 "box_R": [b[1] for b in boxes], "box_he": [b[2] for b in boxes]}
        return self._view(frame, "height", title)

    def render_frame(self, frame: dict, field: str | None = None, title: str = "", mpa_depth=None,
                     capacity: float = 17500.0) -> np.ndarray:
        """The composited picture (H, W [+ panel], 3) uint8 of a recording frame."""
        field = check_field(field or self.field)
        view = self._view(frame, field, "")
        return _composite(view, frame, field, title, mpa_depth, capacity, self.panel)

    def _view(self, frame: dict, field: str, title: str) -> np.ndarray:
        if self.backend == "open3d":
            self._set_camera(frame.get("bucket_pos"))
            self.live.update(frame, field)
            return np.asarray(self.r.render_to_image())[..., :3].copy()
        boxes = list(zip(frame["box_c"], frame["box_R"], frame["box_he"]))
        return self._render_mpl(np.asarray(frame["px"], float), frame_colors(frame, field), boxes, title)

    def _render_mpl(self, p, col, boxes, title):
        import matplotlib.pyplot as plt
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection
        fig = plt.figure(figsize=(self.width / 100, self.height / 100), dpi=100)
        ax = fig.add_subplot(111, projection="3d")
        if len(p) > 15000:
            k = len(p) // 15000 + 1
            p, col = p[::k], col[::k]
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.5, c=col)
        from .sensors import _BOX_CORNERS, _BOX_TRIS
        for c, Rm, he in boxes:
            v = np.asarray(c) + (_BOX_CORNERS * np.asarray(he)) @ np.asarray(Rm).T
            ax.add_collection3d(Poly3DCollection(v[_BOX_TRIS], facecolor=(0.95, 0.7, 0.1, 0.8), edgecolor="k", linewidth=0.2))
        ax.set_xlim(5, 30); ax.set_ylim(-4.5, 4.5); ax.set_zlim(0, 4.5)
        ax.set_box_aspect((25, 9, 4.5)); ax.view_init(elev=28, azim=-140)
        ax.set_title(title, fontsize=8)
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        plt.close(fig)
        return img


def depth_png(depth: np.ndarray, path: str | os.PathLike, scale: int = 4) -> None:
    """Save a (1, H, W) depth image (float [0, 1] or uint8) as an upscaled grey PNG (near = bright)."""
    import imageio.v2 as imageio
    d = np.asarray(depth)[0]
    d = d.astype(np.float32) / 255.0 if d.dtype == np.uint8 else d.astype(np.float32)
    g = (255 * (1.0 - np.clip(d, 0, 1))).astype(np.uint8)
    g = np.kron(g, np.ones((scale, scale), np.uint8))
    imageio.imwrite(path, g)


def ffmpeg_exe() -> str | None:
    """The ffmpeg executable: imageio-ffmpeg's bundled one (a dependency), else one on PATH."""
    try:
        import imageio_ffmpeg
        return imageio_ffmpeg.get_ffmpeg_exe()
    except Exception:
        return shutil.which("ffmpeg")


def write_mp4(frame_dir: str | os.PathLike, pattern: str, out: str | os.PathLike, fps: int = 8) -> str | None:
    """Assemble PNG frames into an MP4 (H.264, yuv420p); returns the path, or None if no ffmpeg
    could encode it."""
    ffmpeg = ffmpeg_exe()
    if ffmpeg is None:
        return None
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-framerate", str(fps), "-i", str(Path(frame_dir) / pattern),
           "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-c:v", "libx264", str(out)]
    try:
        subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    except (subprocess.SubprocessError, OSError):
        cmd[cmd.index("libx264")] = "mpeg4"
        try:
            subprocess.run(cmd, check=True, capture_output=True, timeout=600)
        except (subprocess.SubprocessError, OSError):
            return None
    return str(out)


def mp4_frame_count(path: str | os.PathLike) -> int:
    """Number of frames an MP4 decodes to (imageio-ffmpeg's decoder, counting every frame)."""
    import imageio_ffmpeg
    n, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    return int(n)


class Mp4Writer:
    """Frames (H, W, 3) uint8 straight into an MP4 (imageio-ffmpeg; even sizes are padded)."""

    def __init__(self, path: str | os.PathLike, fps: float = 8.0):
        import imageio_ffmpeg
        self.path, self.fps, self._gen, self._size, self._mod = str(path), float(fps), None, None, imageio_ffmpeg
        self.n = 0

    def write(self, img: np.ndarray) -> None:
        img = np.ascontiguousarray(img[..., :3], dtype=np.uint8)
        h, w = img.shape[:2]
        if self._gen is None:
            self._size = (w + w % 2, h + h % 2)
            self._gen = self._mod.write_frames(self.path, self._size, fps=self.fps, codec="libx264",
                                               pix_fmt_out="yuv420p", macro_block_size=1, quality=7)
            self._gen.send(None)
        if (w, h) != self._size:
            pad = np.zeros((self._size[1], self._size[0], 3), np.uint8)
            pad[:h, :w] = img[: self._size[1], : self._size[0]]
            img = pad
        self._gen.send(img)
        self.n += 1

    def close(self) -> str | None:
        if self._gen is None:
            return None
        self._gen.close()
        self._gen = None
        return self.path

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def render_recordings_job(job: dict) -> None:
    """Render recordings (job["recordings"]: (path, title) pairs) to PNG frames and one MP4, in a
    process of its own: `lhd demo` starts it with multiprocessing's spawn context, so that no
    Taichi is loaded beside Open3D (with Taichi's LLVM in the process, llvmpipe's shader work was
    measured 14x the CPU: docs/viewer.md). Writes job["result"] (JSON: backend, error, mp4,
    frames, timing)."""
    import json
    import sys
    import time

    from PIL import Image
    from tqdm import tqdm

    from lhd_common.drift import DriftGeometry, load_drift

    from .recording import Recording
    t0 = time.perf_counter()
    d = job.get("drift") or {}
    try:
        drift = DriftGeometry(**d) if d else load_drift()
    except TypeError:
        drift = load_drift()
    w, h = job["size"]
    r = FrameRenderer(drift, w, h, backend=job.get("renderer", "auto"), field=job["field"], camera=job["camera"])
    timing = {"renderer_init_s": time.perf_counter() - t0}
    frames_dir = Path(job["frames_dir"])
    start = int(job.get("start", 0))  # a resumed job (`lhd demo`'s watchdog): frames before it are on disk
    # a resumed job assembles the MP4 from all the PNGs at the end instead of streaming it
    writer = Mp4Writer(job["mp4"], fps=job["fps"]) if ffmpeg_exe() and start == 0 else None
    stall_at = int(os.environ.get("LHD_RENDER_STALL_AT", "-1"))  # test hook: hang once at this frame
    per_frame, n = [], 0
    recs = [(Recording.load(p), title) for p, title in job["recordings"]]
    with tqdm(total=sum(len(rec) for rec, _ in recs), initial=start, desc="rendering", unit="frame",
              file=sys.stderr) as bar:
        for rec, title in recs:
            for fr in rec.frames:
                if n < start:
                    r.skip_frame(fr)
                    n += 1
                    continue
                if n == stall_at and not (frames_dir / ".stalled").exists():
                    (frames_dir / ".stalled").touch()
                    time.sleep(3600)  # what Filament's offscreen renderer did now and then (docs/viewer.md)
                t_f = time.perf_counter()
                img = r.render_frame(fr, title=title, mpa_depth=rec.mpa_depth, capacity=job.get("capacity", 17500.0))
                per_frame.append(time.perf_counter() - t_f)
                tmp = frames_dir / ".frame.tmp.png"  # renamed when whole: a killed job leaves no half frame
                Image.fromarray(img).save(tmp, compress_level=1)
                os.replace(tmp, frames_dir / f"frame_{n:05d}.png")
                if writer is not None:
                    writer.write(img)
                n += 1
                bar.update(1)
    mp4 = None
    if writer is not None:
        try:
            mp4 = writer.close()
        except Exception as e:  # an encoder without libx264: assemble the PNGs with whatever ffmpeg can
            print(f"render: streaming the MP4 failed ({type(e).__name__}: {e}); assembling the PNGs", flush=True)
    if mp4 is None and n:
        mp4 = write_mp4(frames_dir, "frame_%05d.png", job["mp4"], fps=job["fps"])
    timing["render_s"] = time.perf_counter() - t0
    if per_frame:
        timing["render_frame_s"] = {"first": per_frame[0], "median": float(np.median(per_frame)), "max": max(per_frame)}
    Path(job["result"]).write_text(json.dumps({"backend": r.backend, "error": r.error, "mp4": mp4, "frames": n,
                                               "timing": timing}))

