"""Pictures for the demo: an Open3D offscreen point-cloud rendering of the soil particles, the
drift (wireframe) and the loader's boxes, with a matplotlib fallback when the offscreen
renderer cannot start (no Vulkan/EGL). `FrameRenderer.backend` says which one is used.
Also: depth images as PNG and the MP4 assembled with the system ffmpeg (or imageio-ffmpeg).
"""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np


def _height_colors(z: np.ndarray, zmax: float = 3.5) -> np.ndarray:
    t = np.clip(z / zmax, 0, 1)[:, None]
    lo, hi = np.array([0.35, 0.27, 0.20]), np.array([0.85, 0.75, 0.60])
    return lo * (1 - t) + hi * t


class FrameRenderer:
    def __init__(self, drift, width: int = 960, height: int = 540, backend: str = "auto"):
        self.drift = drift
        self.width, self.height = int(width), int(height)
        self.backend = None
        self.error = None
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
        self.r.scene.set_background([0.08, 0.08, 0.10, 1.0])
        v, t = self.drift.mesh(n_arc=16, x0=5.0)
        edges = set()
        for a, b, c in t:
            for p, q in ((a, b), (b, c), (c, a)):
                edges.add((min(p, q), max(p, q)))
        ls = o3d.geometry.LineSet(o3d.utility.Vector3dVector(v), o3d.utility.Vector2iVector(np.array(sorted(edges))))
        ls.colors = o3d.utility.Vector3dVector(np.tile([0.35, 0.38, 0.45], (len(edges), 1)))
        self.m_line = R.MaterialRecord(); self.m_line.shader = "unlitLine"; self.m_line.line_width = 1.0
        self.m_pts = R.MaterialRecord(); self.m_pts.shader = "defaultUnlit"; self.m_pts.point_size = 3.0
        self.m_box = R.MaterialRecord(); self.m_box.shader = "defaultLit"; self.m_box.base_color = [0.95, 0.7, 0.1, 1.0]
        self.r.scene.add_geometry("drift", ls, self.m_line)
        self.r.scene.scene.set_sun_light([-0.3, 0.4, -1.0], [1.0, 1.0, 1.0], 60000)
        self.r.scene.scene.enable_sun_light(True)
        self.r.setup_camera(55.0, [22.0, 0.0, 1.0], [8.0, -7.5, 7.5], [0.0, 0.0, 1.0])
        # warm-up frame (the first one takes 1-2 s)
        self.r.render_to_image()

    def _boxes_mesh(self, boxes):
        o3d = self.o3d
        mesh = o3d.geometry.TriangleMesh()
        for c, Rm, he in boxes:
            b = o3d.geometry.TriangleMesh.create_box(*(2 * np.asarray(he, float)))
            b.translate(-np.asarray(he, float))
            b.rotate(np.asarray(Rm, float), center=np.zeros(3))
            b.translate(np.asarray(c, float))
            mesh += b
        mesh.compute_vertex_normals()
        return mesh

    def render(self, particles: np.ndarray, boxes, title: str = "") -> np.ndarray:
        """(H, W, 3) uint8 image of the scene."""
        if self.backend == "open3d":
            o3d = self.o3d
            sc = self.r.scene
            for name in ("soil", "vehicle"):
                if sc.has_geometry(name):
                    sc.remove_geometry(name)
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(particles, float)))
            pc.colors = o3d.utility.Vector3dVector(_height_colors(np.asarray(particles)[:, 2]))
            sc.add_geometry("soil", pc, self.m_pts)
            if boxes:
                sc.add_geometry("vehicle", self._boxes_mesh(boxes), self.m_box)
            return np.asarray(self.r.render_to_image())[..., :3].copy()
        return self._render_mpl(particles, boxes, title)

    def _render_mpl(self, particles, boxes, title):
        import matplotlib.pyplot as plt
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection
        fig = plt.figure(figsize=(self.width / 100, self.height / 100), dpi=100)
        ax = fig.add_subplot(111, projection="3d")
        p = np.asarray(particles)
        if len(p) > 15000:
            p = p[:: len(p) // 15000 + 1]
        ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=0.5, c=_height_colors(p[:, 2]))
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


def write_mp4(frame_dir: str | os.PathLike, pattern: str, out: str | os.PathLike, fps: int = 8) -> str | None:
    """Assemble PNG frames into an MP4 with ffmpeg; returns the path or None (and why) if impossible."""
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        try:
            import imageio_ffmpeg
            ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
        except Exception:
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
