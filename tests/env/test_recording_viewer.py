"""Recordings (lhd_taichi/recording.py) and `lhd view` (lhd_taichi/viewer.py) on a small
synthetic recording: round trip, clear errors, PLY export, and the headless MP4 path
(Open3D offscreen, decoded back to count its frames)."""
import json

import numpy as np
import pytest

from lhd_taichi.recording import FORMAT, VERSION, Recording, RecordingError, check_field, mobilised_strength, subsampled


def _frame(k, n=600, rng=None):
    rng = rng or np.random.default_rng(k)
    x = np.column_stack([rng.uniform(24, 30, n), rng.uniform(-4, 4, n), rng.uniform(0, 2, n)]).astype(np.float32)
    inb = np.zeros(n, bool)
    inb[:20] = True
    x[:20] = [15.0 + 0.1 * k, 0.0, 1.0]
    R = np.eye(3, dtype=np.float32)
    return {"px": x, "speed": rng.uniform(0, 1, n).astype(np.float16), "pressure": rng.uniform(0, 5e4, n).astype(np.float32),
            "plastic": rng.uniform(0, 1, n).astype(np.float16), "state": rng.integers(0, 3, n).astype(np.uint8),
            "in_bucket": inb, "box_c": np.array([[12.0, 0, 1], [15.0, 0, 1], [11.0, -1.2, 0.8]], np.float32),
            "box_R": np.stack([R, R, R]), "box_he": np.array([[1.5, 1.0, 0.5], [0.5, 1.7, 0.6], [0.8, 0.3, 0.8]], np.float32),
            "box_kind": ["front_frame", "bucket", "wheel"], "link_names": ["rear_frame", "bucket"],
            "link_pos": np.zeros((2, 3), np.float32), "link_quat": np.tile(np.float32([0, 0, 0, 1]), (2, 1)),
            "bucket_pos": np.float32([15.0 + 0.1 * k, 0.0, 1.0]), "bucket_quat": np.float32([0, 0, 0, 1]),
            "t": 0.5 * k, "mass": 1000.0 * k, "fill": 1000.0 * k / 17500.0,
            "actions": np.float32([0.5, -0.1, 0.2, -0.3]), "terms": {"reward": 0.1 * k, "r_l": 0.2},
            "ma_depth": np.full((1, 36, 64), 40 * k, np.uint8)}


def _headless_env() -> dict:
    """This process's environment without a display: the renderer's headless path, as on CI."""
    import os
    return {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}


@pytest.fixture()
def rec_path(tmp_path):
    rec = Recording(meta={"loading_index": 1, "control_dt": 1 / 16, "record_every": 8, "capacity": 17500.0,
                          "controller": "test"}, mpa_depth=np.full((1, 44, 84), 90, np.uint8))
    for k in range(3):
        rec.add(subsampled(_frame(k), 2))
    return rec.save(tmp_path / "loading_0001.npz")


def test_round_trip_keeps_frames_fields_and_meta(rec_path):
    r = Recording.load(rec_path)
    assert len(r) == 3 and r.meta["controller"] == "test"
    f0 = _frame(1)
    # subsample 2 keeps every 2nd particle and all 20 in the bucket
    assert len(r.frames[1]["px"]) == len(np.unique(np.r_[np.arange(0, 600, 2), np.arange(20)]))
    assert r.frames[1]["in_bucket"].sum() == 20
    np.testing.assert_allclose(r.frames[1]["px"][:20], f0["px"][:20])
    assert r.frames[2]["mass"] == pytest.approx(2000.0) and r.frames[2]["terms"]["reward"] == pytest.approx(0.2)
    assert r.frames[0]["ma_depth"].shape == (1, 36, 64) and r.mpa_depth.shape == (1, 44, 84)
    assert r.frames[0]["box_kind"] == ["front_frame", "bucket", "wheel"]


def test_other_version_and_foreign_files_are_refused_naming_them(rec_path, tmp_path):
    z = dict(np.load(rec_path))
    z["version"] = np.array(VERSION + 1)
    bad = tmp_path / "v2.npz"
    np.savez(bad, **z)
    with pytest.raises(RecordingError, match=f"version {VERSION + 1}"):
        Recording.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(RecordingError, match=FORMAT):
        Recording.load(other)
    with pytest.raises(RecordingError, match="no such recording"):
        Recording.load(tmp_path / "missing.npz")


def test_unknown_field_is_refused_naming_it(rec_path, capsys):
    with pytest.raises(RecordingError, match="'temperature'"):
        check_field("temperature")
    from lhd_taichi.viewer import main
    assert main([str(rec_path), "--field", "temperature", "--offscreen"]) == 2
    assert "temperature" in capsys.readouterr().err


def test_mobilised_strength_is_zero_isotropic_and_one_on_the_yield_surface():
    phi, c = 30.0, 0.0
    iso = -1e4 * np.eye(3)[None]
    s3, s1 = -3e4, -1e4   # compression negative: (s1 - s3) = -(s1 + s3) sin(30) -> on the surface
    yld = np.diag([s1, 0.5 * (s1 + s3), s3])[None]
    v = mobilised_strength(np.concatenate([iso, yld]), phi, c)
    assert v[0] == pytest.approx(0.0, abs=1e-9) and v[1] == pytest.approx(1.0, rel=1e-6)


def test_ply_export_of_a_frame(rec_path, tmp_path):
    from lhd_taichi.viewer import main
    out = tmp_path / "f1.ply"
    assert main([str(rec_path), "--ply", "1", "--ply-out", str(out), "--field", "pressure"]) == 0
    import open3d as o3d
    pc = o3d.io.read_point_cloud(str(out))
    assert len(pc.points) == len(Recording.load(rec_path).frames[1]["px"]) and pc.has_colors()
    assert main([str(rec_path), "--ply", "7"]) == 2  # out of range, named


def test_view_renders_recording_to_mp4_headless(rec_path, tmp_path):
    """`lhd view REC --out MP4` as a user runs it: its own process, no display. (In a process that has used
    Taichi, Open3D's llvmpipe renderer costs 10-30x: docs/viewer.md; pytest's workers have.)"""
    import subprocess
    import sys
    from lhd_taichi.render import mp4_frame_count
    out = tmp_path / "rec.mp4"
    env = _headless_env()
    r = subprocess.run([sys.executable, "-m", "lhd_taichi.cli", "view", str(rec_path), "--out", str(out), "--size",
                        "192x108", "--camera", "fixed", "--no-progress"], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "offscreen" in r.stdout
    assert mp4_frame_count(out) == 3


def test_eval_record_on_a_non_lhd_env_is_refused_naming_it(tmp_path, capsys):
    from hrl.cli import eval_main
    rc = eval_main(["--env", "hrl.testing:make_toy_env", "--ma", "py:hrl.testing:make_toy_alc", "--positions", "random",
                    "--loadings", "2", "--out", str(tmp_path / "ev"), "--no-progress", "--record"])
    assert rc == 2
    assert "recording needs an lhd Mucking environment" in capsys.readouterr().err


@pytest.mark.skipif(__import__("shutil").which("xvfb-run") is None, reason="needs xvfb-run (apt-get install xvfb)")
def test_interactive_window_opens_under_xvfb_and_takes_a_screenshot(rec_path, tmp_path):
    import subprocess
    import sys
    shot = tmp_path / "shot.png"
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 1024x640x24", sys.executable, "-m", "lhd_taichi.cli", "view", str(rec_path),
           "--screenshot", str(shot), "--quit-after", "2", "--window", "640x360"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "frame 0/2" in r.stdout
    import imageio.v2 as imageio
    img = imageio.imread(shot)
    assert img.shape[:2] == (360, 640) and img[..., :3].std() > 5  # something was drawn


def test_view_exports_a_rerun_rrd_that_reads_back(rec_path, tmp_path, capsys):
    """`lhd view FILE --rrd OUT`: the .rrd read back with rerun's own reader holds the particles of
    every frame (positions equal to the recording's, on the `time` timeline in seconds), the
    loader, the depth images and the scalars."""
    pytest.importorskip("rerun", reason="rerun-sdk (the viewer extra)")
    from rerun.chunk import RrdReader

    from lhd_taichi.rerun_export import rrd_contents
    from lhd_taichi.viewer import main
    out = tmp_path / "rec.rrd"
    assert main([str(rec_path), "--rrd", str(out), "--field", "pressure", "--no-progress"]) == 0
    assert "3 frames" in capsys.readouterr().out
    rows = rrd_contents(out)
    for ent in ("/world/soil", "/world/soil/in_bucket", "/world/loader/boxes", "/world/loader/wheels",
                "/world/loader/links/bucket", "/world/loader/bucket_frame", "/cameras/ma_depth", "/bucket/mass_t",
                "/actions/throttle", "/actions/tilt", "/reward/total", "/reward/r_l"):
        assert rows.get(ent) == 3, (ent, rows)
    assert "/world/drift" in rows and "/cameras/mpa_depth" in rows  # static
    rec = Recording.load(rec_path)
    got = {}
    for ch in RrdReader(str(out)).stream():
        if ch.entity_path != "/world/soil":
            continue
        rb = ch.to_record_batch()
        ts = rb.column("time").cast("int64").to_numpy()
        for t, pos in zip(ts, rb.column("Points3D:positions").to_pylist()):
            got[round(t * 1e-9, 3)] = np.asarray(pos, np.float32)
    assert sorted(got) == [round(f["t"], 3) for f in rec.frames]
    for f in rec.frames:
        np.testing.assert_allclose(got[round(f["t"], 3)], f["px"][~f["in_bucket"]])


_RENDER_LAST = r"""
import sys, numpy as np
from lhd_common.drift import load_drift
from lhd_taichi.recording import Recording
from lhd_taichi.render import FrameRenderer
rec_path, mode, out = sys.argv[1:4]
frames = Recording.load(rec_path).frames
r = FrameRenderer(load_drift(), 320, 180, backend="open3d", field="height", camera="fixed", panel=False)
if mode == "bare":       # the last frame's scene without particles
    frames = [dict(frames[-1], px=frames[-1]["px"][:0], in_bucket=frames[-1]["in_bucket"][:0])]
elif mode == "first":    # the last frame, rendered first
    frames = frames[-1:]
for f in frames:         # "sequence": every frame in turn, the last one kept
    img = r.render_frame(f)
np.save(out, img)
"""


def test_a_frame_rendered_after_others_equals_the_same_frame_rendered_first(rec_path, tmp_path):
    """The offscreen renderer keeps no stale geometry: the soil drawn in the third frame of a run is the soil of a
    new renderer's first frame (until 23 Dec the soil's point cloud, overwritten in place, vanished from the second
    frame on). Each rendering in its own process, as `lhd view` runs (no Taichi beside Open3D; one Filament engine
    a process)."""
    import subprocess
    import sys
    env = _headless_env()
    img = {}
    for mode in ("sequence", "first", "bare"):
        out = tmp_path / f"{mode}.npy"
        r = subprocess.run([sys.executable, "-c", _RENDER_LAST, str(rec_path), mode, str(out)], capture_output=True,
                           text=True, env=env, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        img[mode] = np.load(out).astype(int)
    differ = lambda a, b: int((np.abs(img[a] - img[b]).max(-1) > 24).sum())  # pixels that differ visibly
    assert differ("first", "bare") > 100                  # the particles cover pixels: the test can see them go
    assert differ("sequence", "first") <= 0.02 * differ("first", "bare")  # ... and a later frame draws them too
