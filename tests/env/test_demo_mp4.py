"""`lhd demo` on the small test world: it writes demo.mp4 (imageio-ffmpeg's own ffmpeg, so a
fresh machine gets a video) that decodes to one frame per rendered scene, and `--record`
writes a recording per loading that `lhd view` reads back."""
import json

from lhd_taichi.demo import main
from lhd_taichi.recording import Recording
from lhd_taichi.render import ffmpeg_exe, mp4_frame_count


def test_demo_writes_mp4_with_the_expected_frames_and_a_recording(tmp_path):
    assert ffmpeg_exe() is not None  # the imageio-ffmpeg dependency ships one
    out = tmp_path / "demo"
    rc = main(["--config", "env_test", "--loadings", "1", "--max-duration", "0.5", "--frame-every", "4",
               "--ma", "alc", "--positions", "edge", "--size", "320x180", "--camera", "fixed", "--field", "speed",
               "--out", str(out), "--record", "--record-subsample", "3"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    steps = round(0.5 / (1 / 16))
    assert s["frames"] == -(-steps // 4) == 2
    assert s["mp4"] == str(out / "demo.mp4")
    assert mp4_frame_count(out / "demo.mp4") == s["frames"] == s["mp4_frames"]
    assert len(list((out / "frames").glob("frame_*.png"))) == s["frames"]
    rec = Recording.load(s["recordings"][0])
    assert len(rec) == 2 and rec.meta["subsample"] == 3 and rec.meta["loading_index"] == 1
    assert len(rec.frames[0]["px"]) > 100 and rec.frames[0]["ma_depth"].ndim == 3
    assert rec.frames[1]["t"] > rec.frames[0]["t"]


def test_demo_refuses_unknown_field_naming_it(tmp_path, capsys):
    import pytest
    with pytest.raises(SystemExit):
        main(["--field", "colour", "--out", str(tmp_path)])
    assert "'colour'" in capsys.readouterr().err


def test_a_rendering_process_that_hangs_is_restarted_from_its_next_frame(tmp_path, monkeypatch, capsys):
    """The watchdog (`render_with_watchdog`): a rendering process that writes no frame for --render-stall-s (here the
    test hook LHD_RENDER_STALL_AT hangs it once at frame 1, as Filament's offscreen renderer did) is killed and
    restarted from frame 1; the demo ends with every frame and the MP4 whole."""
    monkeypatch.setenv("LHD_RENDER_STALL_AT", "1")  # the spawned renderer inherits it
    out = tmp_path / "demo"
    rc = main(["--config", "env_test", "--loadings", "1", "--max-duration", "0.5", "--frame-every", "4",
               "--ma", "alc", "--positions", "edge", "--size", "320x180", "--camera", "follow",
               "--out", str(out), "--render-stall-s", "30"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["render_restarts"] >= 1 and s["renderer_error"] is None  # 1, or more after a real stall
    assert "restarting it from there" in capsys.readouterr().out
    assert s["frames"] == 2 and len(list((out / "frames").glob("frame_*.png"))) == 2
    assert mp4_frame_count(out / "demo.mp4") == 2 == s["mp4_frames"]


def test_demo_refuses_a_bad_stall_time(tmp_path):
    import pytest
    with pytest.raises(SystemExit):
        main(["--render-stall-s", "nan", "--out", str(tmp_path)])
