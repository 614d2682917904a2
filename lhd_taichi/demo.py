"""`lhd demo`: the loading demo on the built-in default pile.

Controller A of the paper when it is shipped (`models/A/`: the Mucking Position Agent chooses each
dig position from the drift camera's depth image, the Mucking Agent drives the loading), else the
admittance controller (`configs/alc_tuned.yaml` when it exists, else `configs/alc.yaml`) with its
position rule; `--ma SPEC --positions SPEC` (the `lhd eval` controller specs, e.g. `--ma alc`
`--positions edge`, `--ma sac:models/B --positions random`) pick any other pair. It performs a
sequence of consecutive loadings from one convex pile at the evaluation density (2900 kg/m^3). A tqdm bar shows the progress; per loading it
prints mass [t], duration [s], productivity [t/s], energy [MJ], position error [m] and failure.
Written to `--out` (default out/demo): `frames/frame_NNNNN.png` (Open3D offscreen point-cloud
rendering of the soil particles, the drift and the loader; matplotlib if Open3D's renderer
cannot start, and `summary.json` says which), `loading.mp4`, `depth/ma_NNNNN.png` (on-board
depth camera), `depth/mpa_loading_K.png` (the fixed drift camera before each loading) and
`summary.json` (per-loading records).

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
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--renderer", default="auto", choices=["auto", "open3d", "matplotlib"])
    a = p.parse_args(argv)
    if a.loadings < 1 or a.frame_every < 1:
        p.error("--loadings and --frame-every must be >= 1")
    import imageio.v2 as imageio
    import numpy as np
    from tqdm import tqdm

    from lhd_common.config import CONFIG_DIR

    from .config import load_env_config
    from .envs import MuckingEnv
    from .render import FrameRenderer, depth_png, write_mp4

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
    cfg = load_env_config(a.config, {"pile": {"loadings_per_pile": max(a.loadings, 1)}})
    name = ("controller A (models/A: MPA + MA)" if (ma_spec, pos_spec) == (f"sac:{model_a}", f"mpa:{model_a}")
            else f"loading {ma_spec}, positions {pos_spec}")
    print(f"lhd demo: {name}, {a.loadings} loadings from a convex pile, density "
          f"{cfg.pile.eval_density if cfg.evaluation else cfg.pile.density:.0f} kg/m^3; output {out}/", flush=True)
    t0 = time.perf_counter()
    env = MuckingEnv(cfg, seed=a.seed)
    env.reset_pile(pile_shape="convex", seed=a.seed)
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
        step = 0
        while True:
            if step % a.frame_every == 0:
                # the scene is kept and rendered after the simulation (rendering in between the
                # soil steps was measured 10-50x slower: the renderer's and Taichi's threads fight)
                scenes.append((env.world.particles(env.index).astype(np.float32), env.world.vehicle_boxes(env.index),
                               f"loading {k + 1} t = {step * cfg.control_dt:.1f} s"))
                depth_png(obs["depth"], out / "depth" / f"ma_{frame:05d}.png", scale=6)
                frame += 1
            obs, r, te, tr, info = env.step(np.asarray(ctl.act(obs), np.float32))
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
        tqdm.write(f"{k + 1:>2} {rec['mass'] / 1e3:>9.2f} {rec['duration']:>12.2f} {rec['productivity'] / 1e3:>11.3f} "
                   f"{rec['energy'] / 1e6:>11.3f} {rec['position_error']:>12.3f} {'yes' if rec['failure'] else 'no'}",
                   file=sys.stdout)
    bar.close()
    renderer = FrameRenderer(env.world.drift, w, h, backend=a.renderer)
    if renderer.backend != "open3d":
        print(f"lhd demo: Open3D offscreen rendering unavailable ({renderer.error}); using matplotlib", flush=True)
    for f, (pts, boxes, title) in enumerate(tqdm(scenes, desc="rendering", unit="frame", file=sys.stderr)):
        imageio.imwrite(out / "frames" / f"frame_{f:05d}.png", renderer.render(pts, boxes, title=title))
    mp4 = write_mp4(out / "frames", "frame_%05d.png", out / "loading.mp4", fps=max(1, round(16 / a.frame_every)))
    summary = {"controller": name, "ma": ma_spec, "positions": pos_spec, "renderer": renderer.backend, "renderer_error": renderer.error,
               "frames": frame, "mp4": mp4, "wall_s": round(time.perf_counter() - t0, 1), "loadings": recs}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    ok = [r for r in recs if not r["failure"]]
    print(f"lhd demo: mean mass {np.mean([r['mass'] for r in recs]) / 1e3:.2f} t over {len(recs)} loadings "
          f"({len(recs) - len(ok)} failed); frames {frame} ({renderer.backend}), video {mp4 or 'not written (no ffmpeg)'}; "
          f"{summary['wall_s']:.0f} s", flush=True)
    env.close()
    return 0
