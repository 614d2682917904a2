"""`lhd eval`: the paper's evaluation protocol, the same for every controller.

Sequences of `loadings_per_pile` (20) consecutive loadings, cycling through the initial piles (convex,
concave, left-skewed, right-skewed); the pile is reset at the start of every sequence, at the upper-limit
density (2900 kg/m^3); repeated to N loadings (953 by default, so the last sequence is partial).
Every loading's record is appended to `out_dir/loadings.jsonl` (flushed and fsynced) as soon as it ends;
a rerun with the same settings resumes: complete sequences are kept, a sequence cut short is run again
from its fresh pile (the pile state itself is not saved). Seeds depend on the loading index only.

Outputs: metrics.md and metrics.csv (all / completed loadings: mass, productivity, energy, position error,
failure %), summary.json, and the figures mass_scatter.png (mass vs duration and vs energy),
mass_by_sequence.png (box plot over the position in the sequence of 20) and positions_per_pile.png
(chosen-position histograms per initial pile).
"""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from hrl.config import EvalConfig
from hrl.controllers import load_loading_controller, load_position_controller
from hrl.envs import check_loading_env, loading_record, make_env, target_range

META_KEYS = ("ma", "positions", "loadings_per_pile", "piles", "density", "seed", "env")


def _meta(cfg: EvalConfig) -> dict:
    return {"ma": cfg.ma, "positions": cfg.positions, "loadings_per_pile": cfg.loadings_per_pile,
            "piles": list(cfg.piles), "density": cfg.density, "seed": cfg.seed,
            "env": {"id": cfg.env.id, "kwargs": dict(cfg.env.kwargs)}}


def _read_records(path: Path) -> list[dict]:
    recs = []
    if path.exists():
        with open(path) as f:
            for line in f:
                line = line.strip()
                if not line:
                    continue
                try:
                    recs.append(json.loads(line))
                except json.JSONDecodeError:
                    break  # a torn last line from a killed run
    return recs


def _rewrite(path: Path, recs: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        for r in recs:
            f.write(json.dumps(r) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def run_protocol(cfg: EvalConfig, recorder=None) -> list[dict]:
    out = Path(cfg.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta_path, rec_path = out / "eval_meta.json", out / "loadings.jsonl"
    meta = _meta(cfg)
    if meta_path.exists():
        old = json.loads(meta_path.read_text())
        diff = [k for k in META_KEYS if old.get(k) != meta.get(k)]
        if diff:
            raise ValueError(f"{out} holds an evaluation with different {diff}; use another --out "
                             f"(nothing was changed there)")
    else:
        meta_path.write_text(json.dumps(meta, indent=1))
    recs = _read_records(rec_path)
    L, N = cfg.loadings_per_pile, cfg.loadings
    keep = len(recs) if len(recs) >= N else (len(recs) // L) * L
    if keep != len(recs) or (rec_path.exists() and len(recs) != sum(1 for _ in open(rec_path))):
        _rewrite(rec_path, recs[:keep])
    recs = recs[:keep]
    if len(recs) >= N:
        return recs[:N]

    env = make_env(cfg.env)
    check_loading_env(env)
    yrange = target_range(env, cfg.target_y_range)
    ma = load_loading_controller(cfg.ma, cfg.device)
    pos = load_position_controller(cfg.positions, yrange, cfg.device)
    bar = None
    if cfg.progress:
        from tqdm import tqdm
        bar = tqdm(total=N, initial=len(recs), unit="loading", dynamic_ncols=True, leave=False)
    try:
        with open(rec_path, "a") as f:
            for i in range(len(recs), N):
                seq, k = divmod(i, L)
                pile = cfg.piles[seq % len(cfg.piles)]
                if k == 0:
                    env.unwrapped.reset_pile(pile_shape=pile, max_generation=0, density=cfg.density,
                                             seed=cfg.seed * 100_003 + seq)
                    if hasattr(pos, "seed"):
                        pos.seed(cfg.seed * 7_919 + seq)
                if hasattr(pos, "bind"):
                    pos.bind(env)
                y = float(pos.choose_position(env.unwrapped.position_observation()))
                obs, info = env.reset(seed=(cfg.seed * 1_000_003 + i) % 2**31, options={"target_y": y})
                if hasattr(ma, "bind"):
                    ma.bind(env)
                ma.reset(y)
                if recorder is not None:  # lhd_taichi.recording.LoadingRecorder (`lhd eval --record`)
                    recorder.begin(env, i, pile=pile, target_y=y, ma=cfg.ma, positions=cfg.positions)
                done, steps, info = False, 0, {}
                while not done:
                    act = np.asarray(ma.act(obs), np.float32)
                    if recorder is not None:
                        recorder.step(env, act, obs, info)
                    obs, _, term, trunc, info = env.step(act)
                    done, steps = bool(term or trunc), steps + 1
                rec = loading_record(info, term, trunc)
                rec.update(index=i, sequence=seq, position_in_sequence=k + 1, pile=pile, target_y=y, steps=steps)
                if recorder is not None:
                    rec["recording"] = str(recorder.end(rec))
                f.write(json.dumps(rec) + "\n")
                f.flush()
                os.fsync(f.fileno())
                recs.append(rec)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        env.close()
    return recs


# ---- the metrics table ------------------------------------------------------------------------------------
COLUMNS = [("mass_t", "Mass [t]"), ("productivity_tps", "Productivity [t/s]"), ("energy_MJ", "Energy [MJ]"),
           ("position_error_m", "Position error [m]")]


def _arrays(recs: list[dict]) -> dict[str, np.ndarray]:
    mass = np.array([r["mass"] for r in recs], float) / 1000.0
    dur = np.array([r["duration"] for r in recs], float)
    return {"mass_t": mass, "productivity_tps": mass / np.maximum(dur, 1e-9),
            "energy_MJ": np.array([r["energy"] for r in recs], float) / 1e6,
            "position_error_m": np.array([r["position_error"] for r in recs], float),
            "duration_s": dur, "failure": np.array([r["failure"] for r in recs], bool)}


def metrics(recs: list[dict]) -> dict:
    a = _arrays(recs)
    done = ~a["failure"]
    out = {"n_all": len(recs), "n_completed": int(done.sum()), "failure_pct": 100.0 * float(a["failure"].mean())}
    for key, _ in COLUMNS + [("duration_s", "")]:
        for sub, mask in (("all", np.ones_like(done)), ("completed", done)):
            v = a[key][mask]
            out[f"{sub}/{key}/mean"] = float(v.mean()) if v.size else float("nan")
            out[f"{sub}/{key}/std"] = float(v.std()) if v.size else float("nan")
    return out


def write_table(m: dict, out: Path, title: str) -> None:
    head = ["Loadings", "n"] + [c[1] for c in COLUMNS] + ["Failure"]
    rows = []
    for sub, label in (("all", "all loadings"), ("completed", "completed loadings")):
        cells = [f"{m[f'{sub}/{k}/mean']:.2f} (± {m[f'{sub}/{k}/std']:.2f})" if m[f"n_{sub}"] else "–"
                 for k, _ in COLUMNS]
        rows.append([label, str(m[f"n_{sub}"])] + cells + [f"{m['failure_pct']:.1f} %" if sub == "all" else ""])
    md = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md += ["", "Mean (± standard deviation) over loadings. Productivity is each loading's mass over its duration; "
           "the position error is signed (actual minus target lateral position). A failed loading reached no "
           "end state within the time limit."]
    (out / "metrics.md").write_text("\n".join(md) + "\n")
    with open(out / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["subset", "n"] + [f"{k}_{s}" for k, _ in COLUMNS for s in ("mean", "std")] + ["failure_pct"])
        for sub in ("all", "completed"):
            w.writerow([sub, m[f"n_{sub}"]] + [f"{m[f'{sub}/{k}/{s}']:.6g}" for k, _ in COLUMNS for s in ("mean", "std")]
                       + [f"{m['failure_pct']:.6g}" if sub == "all" else ""])


def write_figures(recs: list[dict], out: Path, piles: list[str], loadings_per_pile: int, yrange, title: str) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    a = _arrays(recs)
    ok, fail = ~a["failure"], a["failure"]
    paths = []

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for axis, key, label in ((ax[0], "duration_s", "Duration [s]"), (ax[1], "energy_MJ", "Energy [MJ]")):
        axis.scatter(a[key][ok], a["mass_t"][ok], s=8, alpha=0.6, label="completed")
        if fail.any():
            axis.scatter(a[key][fail], a["mass_t"][fail], s=14, marker="x", color="red", label="failed")
        axis.set_xlabel(label)
        axis.set_ylabel("Loaded mass [t]")
        axis.grid(alpha=0.3)
    ax[0].legend()
    fig.suptitle(title)
    fig.tight_layout()
    paths.append(out / "mass_scatter.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, axis = plt.subplots(figsize=(8, 4))
    pos = np.array([r["position_in_sequence"] for r in recs])
    groups = [a["mass_t"][pos == k] for k in range(1, loadings_per_pile + 1)]
    axis.boxplot([g if g.size else np.array([np.nan]) for g in groups], positions=list(range(1, loadings_per_pile + 1)))
    axis.set_xlabel("Loading in the sequence")
    axis.set_ylabel("Loaded mass [t]")
    axis.set_title(title)
    axis.grid(alpha=0.3)
    fig.tight_layout()
    paths.append(out / "mass_by_sequence.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(piles), figsize=(3 * len(piles), 3), sharey=True, squeeze=False)
    ys = np.array([r["target_y"] for r in recs])
    pile_of = np.array([r["pile"] for r in recs])
    bins = np.linspace(yrange[0], yrange[1], 12)
    for axis, p in zip(axes[0], piles):
        axis.hist(ys[pile_of == p], bins=bins)
        axis.set_title(p.replace("_", "-"))
        axis.set_xlabel("Mucking position y [m]")
    axes[0][0].set_ylabel("Loadings")
    fig.suptitle(title)
    fig.tight_layout()
    paths.append(out / "positions_per_pile.png")
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def evaluate(cfg: EvalConfig, recorder=None) -> dict:
    recs = run_protocol(cfg, recorder)
    out = Path(cfg.out_dir)
    title = f"{cfg.positions} + {cfg.ma}"
    m = metrics(recs)
    write_table(m, out, title)
    env_range = cfg.target_y_range
    write_figures(recs, out, list(cfg.piles), cfg.loadings_per_pile, env_range, title)
    per_pile = {p: metrics([r for r in recs if r["pile"] == p]) for p in cfg.piles
                if any(r["pile"] == p for r in recs)}
    m["fill_of_capacity_pct"] = 100.0 * m["all/mass_t/mean"] / cfg.capacity_t
    (out / "summary.json").write_text(json.dumps({"controller": {"ma": cfg.ma, "positions": cfg.positions},
                                                  **m, "per_pile": per_pile}, indent=1))
    return m
