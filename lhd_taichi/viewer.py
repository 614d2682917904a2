"""`lhd view FILE`: look at a recording (`lhd demo --record`, `lhd eval --record`;
lhd_taichi/recording.py).

Where a display exists (DISPLAY / WAYLAND_DISPLAY set) it opens an interactive Open3D window
(mouse: rotate, pan, zoom). `--gui classic` (default): Open3D's OpenGL window with keys Space
play/pause, Right/Left (or . ,) step, F colour field, C follow the bucket, P export .ply, S
screenshot, Q quit; the frame's time, bucket mass, fill and actions print to the terminal (seen
working under Xvfb, docs/viewer.md). `--gui filament`: the Open3D GUI with a side panel (play /
pause, frame slider, colour field, follow, figures, export .ply); it did not render under Xvfb
here. Without a display (or with `--offscreen`) it renders the recording to an MP4 (`--out`,
default FILE with .mp4) with the same pictures as `lhd demo` (lhd_taichi/render.py).

    lhd view out/demo/recordings/loading_0001.npz                       # window, or MP4 when headless
    lhd view REC.npz --offscreen --field pressure --out rec.mp4         # MP4 coloured by pressure
    lhd view REC.npz --ply 12 --ply-out frame12.ply                     # frame 12 as a PLY point cloud
    lhd view REC.npz --info                                             # what is in the file
    lhd view REC.npz --rrd rec.rrd --field plastic                      # a Rerun .rrd file (rerun rec.rrd)

Colour fields: height, speed, pressure, plastic (mobilised Mohr-Coulomb strength, 1 = yielding),
state (active / settling / asleep / failed).
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from .recording import FIELDS, Recording, RecordingError, check_field


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _drift(meta: dict):
    from lhd_common.drift import DriftGeometry, load_drift
    d = meta.get("drift") or {}
    try:
        return DriftGeometry(**d) if d else load_drift()
    except TypeError:
        return load_drift()


def write_frame_ply(rec: Recording, index: int, path, field: str = "height") -> Path:
    """Frame `index` of a recording as a binary PLY (positions, colours by `field`, speed as vx,
    pressure); readable by Open3D, MeshLab, CloudCompare."""
    from soil_mpm.measure import write_ply

    from .render import field_colors
    check_field(field)
    if not -len(rec) <= index < len(rec):
        raise RecordingError(f"frame {index} is out of range: the recording has {len(rec)} frames (0..{len(rec) - 1})")
    fr = rec.frames[index]
    x = np.asarray(fr["px"], float)
    p = np.asarray(fr["pressure"], float)
    stress = np.zeros((len(x), 3, 3))
    stress[:, 0, 0] = stress[:, 1, 1] = stress[:, 2, 2] = -p  # the recorded pressure as an isotropic stress
    v = np.zeros((len(x), 3))
    v[:, 0] = np.asarray(fr["speed"], float)  # speed only (the recording keeps |v|)
    return write_ply(path, x, v, stress, field_colors(fr, field))


def render_mp4(rec: Recording, out, field: str = "height", camera: str = "follow", size=(800, 450),
               fps: float | None = None, renderer: str = "auto", progress: bool = True) -> tuple[str, int]:
    """Render every frame of a recording to an MP4 offscreen; returns (path, frames written)."""
    from tqdm import tqdm

    from .render import FrameRenderer, Mp4Writer
    check_field(field)
    meta = rec.meta
    r = FrameRenderer(_drift(meta), size[0], size[1], backend=renderer, field=field, camera=camera)
    if fps is None:
        fps = 1.0 / max(float(meta.get("control_dt", 1 / 16)) * int(meta.get("record_every", 8)), 1e-3)
    title = f"loading {meta.get('loading_index', '?')}: {meta.get('controller', '')}"
    with Mp4Writer(out, fps=fps) as w:
        for fr in tqdm(rec.frames, desc="rendering", unit="frame", file=sys.stderr, disable=not progress):
            w.write(r.render_frame(fr, field=field, title=title, mpa_depth=rec.mpa_depth,
                                   capacity=float(meta.get("capacity", 17500.0))))
        n = w.n
    return str(out), n


class InteractiveViewer:
    """The Open3D GUI window (needs a display)."""

    def __init__(self, rec: Recording, path: Path, field: str = "height", follow: bool = True,
                 screenshot: str | None = None, quit_after: float | None = None, window_size=(1280, 760)):
        import open3d as o3d

        from .render import FIXED_VIEW, drift_mesh, follow_view, materials, update_scene
        self.o3d, self.rec, self.path, self.field = o3d, rec, path, field
        self.update_scene, self.follow_view, self.fixed = update_scene, follow_view, FIXED_VIEW
        gui, R = o3d.visualization.gui, o3d.visualization.rendering
        self.gui = gui
        self.app = gui.Application.instance
        self.app.initialize()
        self.win = self.app.create_window(f"lhd view - {path.name}", *window_size)
        em = self.win.theme.font_size
        self.widget = gui.SceneWidget()
        self.widget.scene = R.Open3DScene(self.win.renderer)
        self.widget.scene.set_background([0.07, 0.07, 0.09, 1.0])
        self.widget.scene.view.set_post_processing(False)
        self.mats = materials(o3d)
        self.widget.scene.add_geometry("drift", drift_mesh(o3d, _drift(rec.meta)), self.mats["mesh"])
        self.panel = gui.Vert(0.5 * em, gui.Margins(em, em, em, em))
        self.play = gui.Button("Play")
        self.play.set_on_clicked(self._toggle)
        self.slider = gui.Slider(gui.Slider.INT)
        self.slider.set_limits(0, max(len(rec) - 1, 0))
        self.slider.set_on_value_changed(lambda v: self.show(int(v)))
        self.combo = gui.Combobox()
        for f in FIELDS:
            self.combo.add_item(f)
        self.combo.selected_text = field
        self.combo.set_on_selection_changed(self._field)
        self.follow = gui.Checkbox("follow bucket")
        self.follow.checked = follow
        self.follow.set_on_checked(lambda c: self.show(self.k))
        self.info = gui.Label("")
        ply = gui.Button("export .ply")
        ply.set_on_clicked(self._ply)
        for w in (gui.Label(f"{path.name}: {len(rec)} frames"), self.play, gui.Label("frame"), self.slider,
                  gui.Label("colour field"), self.combo, self.follow, ply, self.info):
            self.panel.add_child(w)
        self.win.add_child(self.widget)
        self.win.add_child(self.panel)
        self.win.set_on_layout(self._layout)
        self.playing, self.k, self._acc, self._ticks = False, 0, 0.0, 0
        self.dt = float(rec.meta.get("control_dt", 1 / 16)) * int(rec.meta.get("record_every", 8))
        self.screenshot, self.quit_after = screenshot, quit_after
        self._t_open = None
        self.win.set_on_tick_event(self._tick)
        self.show(0, reset_camera=True)

    def _layout(self, ctx):
        r = self.win.content_rect
        pw = 18 * self.win.theme.font_size
        self.widget.frame = self.gui.Rect(r.x, r.y, r.width - pw, r.height)
        self.panel.frame = self.gui.Rect(r.x + r.width - pw, r.y, pw, r.height)

    def _toggle(self):
        self.playing = not self.playing
        self.play.text = "Pause" if self.playing else "Play"

    def _field(self, text, _idx):
        self.field = text
        self.show(self.k)

    def _ply(self):
        out = self.path.with_name(f"{self.path.stem}_frame{self.k:04d}.ply")
        write_frame_ply(self.rec, self.k, out, self.field)
        self.info.text = f"wrote {out.name}"

    def show(self, k: int, reset_camera: bool = False) -> None:
        self.k = int(np.clip(k, 0, len(self.rec) - 1))
        fr = self.rec.frames[self.k]
        self.update_scene(self.o3d, self.widget.scene, fr, self.field, self.mats)
        if self.follow.checked or reset_camera:
            fov, look, eye = self.follow_view(fr["bucket_pos"]) if self.follow.checked else self.fixed
            self.widget.scene.camera.look_at(list(look), list(eye), [0.0, 0.0, 1.0])
            if reset_camera:
                bbox = self.widget.scene.bounding_box
                self.widget.setup_camera(fov, bbox, list(look))
                self.widget.scene.camera.look_at(list(look), list(eye), [0.0, 0.0, 1.0])
        a = fr["actions"]
        self.info.text = (f"frame {self.k}/{len(self.rec) - 1}\nt = {fr['t']:.2f} s\nbucket {fr['mass'] / 1e3:.2f} t "
                          f"({100 * fr['fill']:.0f} %)\nthrottle {a[0]:+.2f} steer {a[1]:+.2f}\n"
                          f"lift {a[2]:+.2f} tilt {a[3]:+.2f}")
        if int(self.slider.int_value) != self.k:
            self.slider.int_value = self.k
        self.win.post_redraw()

    def _tick(self) -> bool:
        import time
        now = time.monotonic()
        if self._t_open is None:
            self._t_open = now
        self._ticks += 1
        if self.playing:
            self._acc += 1 / 30
            if self._acc >= self.dt:
                self._acc = 0.0
                self.show((self.k + 1) % len(self.rec))
        return self.playing

    def _quit(self) -> None:
        if not self.screenshot:
            self.app.quit()
            return

        def on_image(img):  # called by the renderer with the next frame of the 3D view
            import imageio.v2 as imageio
            imageio.imwrite(self.screenshot, np.asarray(img)[..., :3])
            print(f"lhd view: screenshot {self.screenshot} (the 3D view)", flush=True)
            self.app.quit()
        self.widget.scene.scene.render_to_image(on_image)
        self.win.post_redraw()

    def run(self) -> None:
        if self.quit_after is not None:  # a timer thread hands the quit to the GUI thread
            import threading

            def later():
                self.app.post_to_main_thread(self.win, self._quit)
            threading.Timer(self.quit_after, later).start()
            self.quit_after = None
        self.app.run()


class LegacyViewer:
    """Open3D's classic OpenGL window (o3d.visualization.VisualizerWithKeyCallback): works where
    the Filament GUI does not (it rendered under Xvfb here; the Filament window did not).
    Keys: Space play/pause, Right/Left (or . and ,) next/previous frame, F next colour field,
    C follow the bucket on/off, P export the frame as .ply, S screenshot PNG, Q/Esc quit.
    The frame's time, bucket mass, fill and actions are printed to the terminal."""

    def __init__(self, rec: Recording, path: Path, field: str = "height", follow: bool = True,
                 screenshot: str | None = None, quit_after: float | None = None, window_size=(1280, 760)):
        import open3d as o3d

        from .render import drift_mesh, follow_view, frame_colors, vehicle_meshes
        self.o3d, self.rec, self.path, self.field, self.follow = o3d, rec, path, field, follow
        self.follow_view, self.frame_colors, self.vehicle_meshes = follow_view, frame_colors, vehicle_meshes
        self.screenshot, self.quit_after = screenshot, quit_after
        self.vis = o3d.visualization.VisualizerWithKeyCallback()
        if not self.vis.create_window(f"lhd view - {path.name}", *window_size):
            raise RecordingError("lhd view: could not open an Open3D window (no usable OpenGL display); "
                                 "use --offscreen for an MP4")
        opt = self.vis.get_render_option()
        opt.background_color = np.array([0.07, 0.07, 0.09])
        opt.point_size = 3.0
        opt.light_on = False  # the meshes carry their baked shading (render._bake)
        self.vis.add_geometry(drift_mesh(o3d, _drift(rec.meta)))
        self.k, self.playing, self.names, self._geoms, self.quit = 0, False, [], [], False
        self.dt = float(rec.meta.get("control_dt", 1 / 16)) * int(rec.meta.get("record_every", 8))
        for key, fn in ((32, self._toggle), (262, lambda: self.step(1)), (263, lambda: self.step(-1)),
                        (ord("."), lambda: self.step(1)), (ord(","), lambda: self.step(-1)),
                        (ord("F"), self._next_field), (ord("C"), self._toggle_follow), (ord("P"), self._ply),
                        (ord("S"), self._shot), (ord("Q"), self._quit), (256, self._quit)):
            self.vis.register_key_callback(key, lambda vis, fn=fn: (fn(), False)[1])
        self.show(0, first=True)

    def _toggle(self):
        self.playing = not self.playing

    def _next_field(self):
        self.field = FIELDS[(FIELDS.index(self.field) + 1) % len(FIELDS)]
        print(f"colour field: {self.field}", flush=True)
        self.show(self.k)

    def _toggle_follow(self):
        self.follow = not self.follow
        self.show(self.k)

    def _ply(self):
        out = self.path.with_name(f"{self.path.stem}_frame{self.k:04d}.ply")
        write_frame_ply(self.rec, self.k, out, self.field)
        print(f"wrote {out}", flush=True)

    def _shot(self, path: str | None = None):
        p = path or str(self.path.with_name(f"{self.path.stem}_view{self.k:04d}.png"))
        self.vis.capture_screen_image(p, do_render=True)
        print(f"lhd view: screenshot {p}", flush=True)

    def _quit(self):
        self.quit = True

    def step(self, d: int):
        self.show((self.k + d) % len(self.rec))

    def show(self, k: int, first: bool = False) -> None:
        o3d = self.o3d
        self.k = int(k)
        fr = self.rec.frames[self.k]
        for g in self._geoms:
            self.vis.remove_geometry(g, reset_bounding_box=False)
        self._geoms = []
        x = np.asarray(fr["px"], float)
        if len(x):
            pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x))
            pc.colors = o3d.utility.Vector3dVector(self.frame_colors(fr, self.field))
            self._geoms.append(pc)
        boxes = list(zip(fr["box_c"], fr["box_R"], fr["box_he"]))
        if boxes:
            self._geoms += [m for m in self.vehicle_meshes(o3d, boxes, fr.get("box_kind")).values() if len(m.vertices)]
        for g in self._geoms:
            self.vis.add_geometry(g, reset_bounding_box=first)
        if self.follow or first:
            _, look, eye = self.follow_view(fr["bucket_pos"])
            ctr = self.vis.get_view_control()
            front = (eye - look) / np.linalg.norm(eye - look)
            ctr.set_lookat(look.tolist()); ctr.set_front(front.tolist()); ctr.set_up([0.0, 0.0, 1.0])
            ctr.set_zoom(0.35)
        a = fr["actions"]
        print(f"frame {self.k}/{len(self.rec) - 1}  t = {fr['t']:6.2f} s  bucket {fr['mass'] / 1e3:5.2f} t "
              f"({100 * fr['fill']:4.1f} %)  throttle {a[0]:+.2f} steer {a[1]:+.2f} lift {a[2]:+.2f} tilt {a[3]:+.2f}"
              f"  [{self.field}]", flush=True)

    def run(self) -> None:
        import time
        t_open = last = time.monotonic()
        while not self.quit and self.vis.poll_events():
            self.vis.update_renderer()
            now = time.monotonic()
            if self.playing and now - last >= self.dt:
                last = now
                self.step(1)
            if self.quit_after is not None and now - t_open >= self.quit_after:
                if self.screenshot:
                    self._shot(self.screenshot)
                break
            time.sleep(0.01)
        self.vis.destroy_window()


def _info(rec: Recording, path: Path) -> str:
    n = [len(f["px"]) for f in rec.frames]
    m = rec.meta
    return (f"{path}: lhd-recording v1, loading {m.get('loading_index')}, {len(rec)} frames "
            f"(every {m.get('record_every')} control steps), {min(n)}-{max(n)} particles/frame "
            f"(subsample {m.get('subsample')}), t = {rec.frames[0]['t']:.2f}..{rec.frames[-1]['t']:.2f} s, "
            f"final bucket mass {rec.frames[-1]['mass'] / 1e3:.2f} t; controller {m.get('controller', '?')}; "
            f"result {m.get('result', {})}")


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd view", description="View a recording: an interactive Open3D window "
                                "where a display exists, else an MP4 rendered offscreen.")
    p.add_argument("file", help="a recording (.npz from --record)")
    p.add_argument("--field", default="height", help=f"particle colour field: {' | '.join(FIELDS)}")
    p.add_argument("--camera", default="follow", choices=["follow", "fixed"])
    p.add_argument("--offscreen", action="store_true", help="render to MP4 even where a display exists")
    p.add_argument("--out", help="MP4 path (default: FILE with .mp4)")
    p.add_argument("--size", default="800x450", help="MP4 frame size WxH of the 3D view")
    p.add_argument("--fps", type=float, help="MP4 frame rate (default: real time)")
    p.add_argument("--renderer", default="auto", choices=["auto", "open3d", "matplotlib"])
    p.add_argument("--ply", type=int, metavar="FRAME", help="export frame FRAME as a .ply point cloud and exit")
    p.add_argument("--ply-out", help="PLY path (default: FILE_frameNNNN.ply)")
    p.add_argument("--info", action="store_true", help="print what the recording holds and exit")
    p.add_argument("--rrd", nargs="?", const="", default=None, metavar="OUT",
                   help="write the recording as a Rerun .rrd file (default OUT: FILE with .rrd) and exit "
                   "(lhd_taichi/rerun_export.py; open it with `rerun OUT`)")
    p.add_argument("--screenshot", help="(window) save a screenshot PNG before --quit-after closes it")
    p.add_argument("--quit-after", type=float, help="(window) close after this many seconds")
    p.add_argument("--window", default="1280x760", help="(window) size WxH")
    p.add_argument("--gui", default="classic", choices=["classic", "filament"],
                   help="(window) classic: Open3D's OpenGL window with key controls (default; seen working under "
                   "Xvfb); filament: the Open3D GUI with a side panel (did not render under Xvfb here)")
    p.add_argument("--no-progress", action="store_true")
    a = p.parse_args(argv)
    path = Path(a.file)
    try:
        check_field(a.field)
        w, h = (int(v) for v in a.size.lower().split("x"))
        if not (16 <= w <= 4096 and 16 <= h <= 4096):
            raise RecordingError(f"--size must be within 16..4096 per side, got {a.size}")
        rec = Recording.load(path)
        if a.info:
            print(_info(rec, path))
            return 0
        if a.ply is not None:
            out = Path(a.ply_out or path.with_name(f"{path.stem}_frame{a.ply:04d}.ply"))
            write_frame_ply(rec, a.ply, out, a.field)
            print(f"lhd view: frame {a.ply} -> {out}")
            return 0
        if a.rrd is not None:
            from .rerun_export import export_rrd
            out, n = export_rrd(rec, Path(a.rrd or path.with_suffix(".rrd")), a.field, progress=not a.no_progress)
            print(f"lhd view: {n['frames']} frames ({n['points']} points, {n['scalars']} scalars) -> {out} "
                  f"(open with `rerun {out}`)")
            return 0
        if has_display() and not a.offscreen:
            ww, wh = (int(v) for v in a.window.lower().split("x"))
            cls = InteractiveViewer if a.gui == "filament" else LegacyViewer
            cls(rec, path, a.field, follow=a.camera == "follow", screenshot=a.screenshot,
                quit_after=a.quit_after, window_size=(ww, wh)).run()
            return 0
        out = Path(a.out or path.with_suffix(".mp4"))
        mp4, n = render_mp4(rec, out, a.field, a.camera, (w, h), a.fps, a.renderer, progress=not a.no_progress)
        print(f"lhd view: {n} frames -> {mp4}" + ("" if has_display() else " (no display: rendered offscreen)"))
        return 0
    except RecordingError as e:
        print(f"lhd view: {e}", file=sys.stderr)
        return 2
    except ValueError as e:  # e.g. a malformed --size
        print(f"lhd view: {e}", file=sys.stderr)
        return 2
