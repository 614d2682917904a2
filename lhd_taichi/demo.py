"""`lhd demo`: the loading demo on the built-in default pile.

Controller A of the paper when it is shipped (`models/A/`: the Mucking Position Agent chooses each
dig position from the drift camera's depth image, the Mucking Agent drives the loading), else the
admittance controller (`configs/alc_tuned.yaml` when it exists, else `configs/alc.yaml`) with its
position rule; `--ma SPEC --positions SPEC` (the `lhd eval` controller specs, e.g. `--ma alc`
`--positions edge`, `--ma sac:models/B --positions random`) pick any other pair. It performs a
sequence of consecutive loadings from one convex pile at the evaluation density (2900 kg/m^3). A tqdm bar shows the progress; per loading it
prints mass [t], duration [s], productivity [t/s], energy [MJ], position error [m] and failure.
Written to `--out` (default out/demo): `frames/frame_NNNNN.png` (Open3D offscreen rendering in a
process of its own after the loadings,
lhd_taichi/render.py: the shaded drift, the loader, the particles coloured by `--field`, the bucket's
contents, a camera following the bucket (`--camera fixed` for a fixed one), an overlay with time,
bucket mass, fill and the four actions, the MA's and MPA's depth images beside it; matplotlib if
Open3D's renderer cannot start, and `summary.json` says which), `demo.mp4` (H.264, with the ffmpeg
imageio-ffmpeg ships), `depth/ma_NNNNN.png` (on-board depth camera), `depth/mpa_loading_K.png`
(the fixed drift camera before each loading) and `summary.json` (per-loading records).
`--record [DIR]` also writes one recording per loading (DIR/loading_NNNN.npz, default
OUT/recordings; lhd_taichi/recording.py) for `lhd view`.

The first run builds and settles the default pile (cached in .cache/piles/, minutes on 2 cores).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int | None:
    p = argparse.ArgumentParser(prog="lhd demo", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="out/demo")
    p.add_argument("--loadings", type=int, default=3)
    p.add_argument("--config", default="env_eval")
    p.add_argument("--alc", default="", help="ALC config (default: configs/alc_tuned.yaml if present, else alc.yaml)")
    p.add_argument("--ma", default="", help="loading controller spec (default: sac:models/A if shipped, else the ALC)")
    p.add_argument("--positions", default="", help="position controller spec (default: mpa:models/A if shipped, "
                   "else the ALC's edge rule)")
    p.add_argument("--frame-every", type=int, default=8, help="render a frame every N control steps (16 Hz)")
    p.add_argument("--size", default="800x450", help="frame size WxH")
    p.add_argument("--render-stall-s", type=float, default=120.0,
                   help="restart the rendering process from its next frame when it writes none for this long")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--renderer", default="auto", choices=["auto", "open3d", "matplotlib"])
    p.add_argument("--max-duration", type=float, default=None, help="cut each loading after this many seconds "
                   "(default: the config's max_duration, 48 s)")
    p.add_argument("--field", default="height", help="particle colour field: height | speed | pressure | plastic | state")
    p.add_argument("--camera", default="follow", help="follow (the bucket) | fixed")
    p.add_argument("--record", nargs="?", const="", default=None, metavar="DIR",
                   help="write a recording per loading (default DIR: OUT/recordings); view with `lhd view FILE`")
    p.add_argument("--record-subsample", type=int, default=1, metavar="K",
                   help="keep every K-th particle in the recordings (and all in the bucket)")
    a = p.parse_args(argv)
    if not (a.render_stall_s > 0 and a.render_stall_s < float("inf")):
        p.error(f"--render-stall-s must be a positive number of seconds, got {a.render_stall_s}")
    if a.loadings < 1 or a.frame_every < 1 or a.record_subsample < 1:
        p.error("--loadings, --frame-every and --record-subsample must be >= 1")
    from .recording import FIELDS
    from .render import CAMERAS
    if a.field not in FIELDS:
        p.error(f"unknown --field '{a.field}' (known: {', '.join(FIELDS)})")
    if a.camera not in CAMERAS:
        p.error(f"unknown --camera '{a.camera}' (known: {', '.join(CAMERAS)})")
    import numpy as np
    from tqdm import tqdm

    from lhd_common.config import CONFIG_DIR, ConfigError

    from .config import load_env_config
    from .envs import MuckingEnv
    from .recording import LoadingRecorder, Recording, drift_meta
    from .render import depth_png, mp4_frame_count

    out = Path(a.out)
    (out / "frames").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(parents=True, exist_ok=True)
    alc_name = a.alc or ("alc_tuned" if (CONFIG_DIR / "alc_tuned.yaml").exists() else "alc")
    model_a = CONFIG_DIR.parent / "models" / "A"
    shipped_a = (model_a / "ma_policy.pt").is_file() and (model_a / "mpa_policy.pt").is_file()
    ma_spec = a.ma or (f"sac:{model_a}" if shipped_a else f"alc:{alc_name}")
    pos_spec = a.positions or (f"mpa:{model_a}" if shipped_a and not a.ma else f"edge:{alc_name}")
    if ma_spec == "alc":
        ma_spec = f"alc:{alc_name}"
    over = {"pile": {"loadings_per_pile": max(a.loadings, 1)}}
    if a.max_duration is not None:
        over["max_duration"] = a.max_duration
    try:
        cfg = load_env_config(a.config, over)
    except ConfigError as e:
        print(f"lhd demo: {e}", file=sys.stderr)
        return 2
    name = ("controller A (models/A: MPA + MA)" if (ma_spec, pos_spec) == (f"sac:{model_a}", f"mpa:{model_a}")
            else f"loading {ma_spec}, positions {pos_spec}")
    print(f"lhd demo: {name}, {a.loadings} loadings from a convex pile, density "
          f"{cfg.pile.eval_density if cfg.evaluation else cfg.pile.density:.0f} kg/m^3; output {out}/", flush=True)
    t0 = time.perf_counter()
    timing = {}
    env = MuckingEnv(cfg, seed=a.seed)
    env.reset_pile(pile_shape="convex", seed=a.seed)
    timing["setup_s"] = time.perf_counter() - t0  # world, pile (built and settled on a first run, then cached)
    t_sim = time.perf_counter()
    w, h = (int(v) for v in a.size.lower().split("x"))
    yrange = (-cfg.target_y_range, cfg.target_y_range)
    # the controllers are resolved by hrl's spec strings (the demo is the one place lhd_taichi uses hrl)
    from hrl.controllers import load_loading_controller, load_position_controller
    try:
        ctl = load_loading_controller(ma_spec)
        pos = load_position_controller(pos_spec, yrange)
    except (ValueError, TypeError, FileNotFoundError) as e:
        print(f"lhd demo: {e}", file=sys.stderr)
        return 2
    if hasattr(pos, "seed"):
        pos.seed(a.seed)
    recs, frame, scenes = [], 0, []
    scratch = out / ".scenes"
    scratch.mkdir(exist_ok=True)
    rec_dir = None if a.record is None else Path(a.record or out / "recordings")
    recorder = LoadingRecorder(rec_dir or out, every=a.frame_every, subsample=a.record_subsample,
                               meta={"controller": name, "ma": ma_spec, "positions": pos_spec, "config": a.config},
                               keep_frames=True)
    bar = tqdm(total=a.loadings * cfg.max_steps, desc="loading", unit="step", file=sys.stderr)
    hdr = f"{'#':>2} {'mass [t]':>9} {'duration [s]':>12} {'prod. [t/s]':>11} {'energy [MJ]':>11} {'pos. err [m]':>12} failure"
    tqdm.write(hdr, file=sys.stdout)
    for k in range(a.loadings):
        if hasattr(pos, "bind"):
            pos.bind(env)
        y = float(pos.choose_position(env.position_observation()))
        obs, info = env.reset(seed=a.seed + k, options={"target_y": y})
        if hasattr(ctl, "bind"):
            ctl.bind(env)
        ctl.reset(y)
        depth_png(env.position_observation(), out / "depth" / f"mpa_loading_{k + 1}.png", scale=6)
        recorder.begin(env, k + 1, target_y=y)
        step, info = 0, {}
        while True:
            act = np.asarray(ctl.act(obs), np.float32)
            if step % a.frame_every == 0:
                # the frames are kept and rendered after the simulation, in a process without Taichi
                # (with Taichi loaded llvmpipe's rendering cost ~10-80x the CPU; docs/viewer.md)
                depth_png(obs["depth"], out / "depth" / f"ma_{frame:05d}.png", scale=6)
                frame += 1
            recorder.step(env, act, obs, info)
            obs, r, te, tr, info = env.step(act)
            step += 1
            bar.update(1)
            if te or tr:
                break
        bar.update(cfg.max_steps - step)
        rec = {key: info[key] for key in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction",
                                         "flatness", "pile_shape", "density")}
        rec["target_y"] = y
        rec["productivity"] = rec["mass"] / max(rec["duration"], 1e-9)
        recs.append(rec)
        mpa, scene_meta = recorder.rec.mpa_depth, dict(recorder.rec.meta)
        if rec_dir is not None:
            rec["recording"] = str(recorder.end(rec))
        title = f"loading {k + 1}: {name}"
        # the loading's full-resolution frames go to a scratch recording that the renderer reads
        scenes.append((str(Recording(meta=scene_meta, frames=recorder.frames, mpa_depth=mpa)
                           .save(scratch / f"loading_{k + 1:04d}.npz", compressed=False)), title))
        tqdm.write(f"{k + 1:>2} {rec['mass'] / 1e3:>9.2f} {rec['duration']:>12.2f} {rec['productivity'] / 1e3:>11.3f} "
                   f"{rec['energy'] / 1e6:>11.3f} {rec['position_error']:>12.3f} {'yes' if rec['failure'] else 'no'}",
                   file=sys.stdout)
    bar.close()
    timing["simulation_s"] = time.perf_counter() - t_sim  # the loadings (soil, vehicle, controllers, recording)
    # rendered in a process of its own, spawned so that no Taichi is loaded beside Open3D (with
    # Taichi's LLVM in the process llvmpipe's shader work cost 14x the CPU; docs/viewer.md)
    t_r = time.perf_counter()
    for old in (out / "frames").glob("frame_*.png"):
        old.unlink()
    job = {"recordings": scenes, "frames_dir": str(out / "frames"), "mp4": str(out / "demo.mp4"),
           "fps": max(1, round(16 / a.frame_every)), "size": [w, h], "field": a.field, "camera": a.camera,
           "renderer": a.renderer, "capacity": float(cfg.capacity), "drift": drift_meta(env.world.drift),
           "result": str(scratch / "render.json")}
    res = render_with_watchdog(job, stall_s=a.render_stall_s)
    for f in scratch.glob("*"):
        f.unlink()
    scratch.rmdir()
    if res["backend"] != "open3d":
        print(f"lhd demo: Open3D offscreen rendering unavailable ({res['error']}); "
              f"{'used matplotlib' if res['backend'] else 'no frames'}", flush=True)
    mp4 = res["mp4"]
    timing.update(res["timing"])
    timing["render_s"] = time.perf_counter() - t_r
    timing = {k: (round(v, 2) if isinstance(v, float) else {kk: round(vv, 3) for kk, vv in v.items()})
              for k, v in timing.items()}
    summary = {"controller": name, "ma": ma_spec, "positions": pos_spec, "renderer": res["backend"], "renderer_error": res["error"],
               "render_restarts": res.get("restarts", 0),
               "field": a.field, "camera": a.camera, "size": [w, h], "frames": frame, "mp4": mp4,
               "mp4_frames": mp4_frame_count(mp4) if mp4 else 0, "recordings": [str(p) for p in recorder.paths],
               "wall_s": round(time.perf_counter() - t0, 1), "timing": timing, "loadings": recs}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    ok = [r for r in recs if not r["failure"]]
    print(f"lhd demo: mean mass {np.mean([r['mass'] for r in recs]) / 1e3:.2f} t over {len(recs)} loadings "
          f"({len(recs) - len(ok)} failed); frames {frame} ({res['backend']}), video {mp4 or 'not written (no ffmpeg)'}; "
          f"{summary['wall_s']:.0f} s (setup {timing['setup_s']:.0f} s, loadings {timing['simulation_s']:.0f} s, "
          f"rendering {timing['render_s']:.0f} s)", flush=True)
    env.close()
    return 0


#: a rendering process restarted this many times without a frame between is given up
RENDER_MAX_RESTARTS = 3


def render_with_watchdog(job: dict, stall_s: float = 120.0, poll_s: float = 1.0) -> dict:
    """`render_recordings_job` in a spawned process, restarted from its next frame when it writes no frame for
    `stall_s` seconds. Open3D's offscreen Filament renderer on llvmpipe hung now and then inside a frame, spinning
    (23 Dec: twice in about five `make demo`s, after 5 and 8 of 76-77 frames, while the same recordings rendered alone
    took at most 25 s a frame; Filament's tracker reports races in its offscreen flushAndWait), and the demo then
    never ended. A resumed job skips the frames on disk (advancing the follow camera over them, so the frames are
    those of an uninterrupted run) and assembles the MP4 from all the PNGs. Returns the job's result with "restarts";
    after RENDER_MAX_RESTARTS restarts in a row that wrote no frame, a result that names the failure (the loadings'
    records and the frames so far are kept)."""
    import multiprocessing as mp
    from .render import render_recordings_job
    frames_dir, result = Path(job["frames_dir"]), Path(job["result"])
    ctx = mp.get_context("spawn")

    def frames_done() -> int:
        return len(list(frames_dir.glob("frame_*.png")))

    restarts, stuck = 0, 0
    while True:
        start = frames_done()
        result.unlink(missing_ok=True)
        proc = ctx.Process(target=render_recordings_job, args=({**job, "start": start},), name="lhd-demo-render")
        proc.start()
        last, t_last, killed = start, time.monotonic(), False
        while proc.is_alive():
            proc.join(poll_s)
            n = frames_done()
            if n != last:
                last, t_last = n, time.monotonic()
            elif proc.is_alive() and time.monotonic() - t_last > stall_s:
                proc.kill()
                proc.join()
                killed = True
        if not killed:
            if proc.exitcode == 0 and result.exists():
                return {**json.loads(result.read_text()), "restarts": restarts}
            return {"backend": None, "mp4": None, "frames": last, "timing": {}, "restarts": restarts,
                    "error": f"the rendering process ended with exit code {proc.exitcode}"}
        restarts += 1
        stuck = stuck + 1 if last == start else 0
        if stuck >= RENDER_MAX_RESTARTS:
            return {"backend": None, "mp4": None, "frames": last, "timing": {}, "restarts": restarts,
                    "error": f"the rendering process wrote no frame for {stall_s:.0f} s, {stuck} times in a row at "
                             f"frame {last}"}
        print(f"lhd demo: the rendering process wrote no frame for {stall_s:.0f} s (at frame {last}); "
              f"restarting it from there", flush=True)
