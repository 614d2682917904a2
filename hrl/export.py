"""`lhd export RUN_DIR MODEL_DIR`: ship a trained run as a small, committed model directory.

Written to MODEL_DIR (e.g. models/B):

    ma_policy.pt / mpa_policy.pt   the acting policies (what `lhd eval --ma sac:MODEL_DIR` and the demo load):
                                   the run's last, or with `--snapshot N` its snapshots at loading N
                                   (snapshots/*_policy_LN.pt, e.g. the one a validation chose)
    resume.pt                      the run's last checkpoint without its replay buffers (but those of at most
                                   `keep_buffers_upto` transitions; networks, targets,
                                   optimisers, alpha, normaliser, counters, RNG states): a later session on a
                                   fresh machine continues from it with `lhd train CONFIG --resume` after copying
                                   it to OUT/checkpoints/last.pt; the buffers start empty (and an RLPD prior
                                   buffer is refilled by its controller)
    config.yaml                    the run's full config
    info.json                      environment steps, loadings, MA/MPA updates, wall-clock and CPU hours,
                                   sessions, and the last loadings' means
    curve.png                      the training curve from the run's TensorBoard log (per loading: payload,
                                   energy, failure, MA return; and the behaviour-cloning loss of pre-training)
    snapshots/, tb/                with `with_log` (a run saved mid-way, to resume elsewhere): the policies along
                                   the run (only every `snapshot_stride`-th loading's) and the TensorBoard log

`unpack(MODEL_DIR, RUN_DIR)` is the inverse: it rebuilds a run directory from a model directory (a fresh machine
that lost runs/), so that `lhd train CONFIG --resume` continues it (replay buffers empty), `lhd export` ships it
again, and its snapshots and policies are where the run's config and later steps expect them.
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np

from hrl import checkpoint as ckpt

CURVE_TAGS = [("loading/mass_t", "payload [t]"), ("loading/energy_MJ", "energy [MJ]"),
              ("loading/failure", "failure (0/1)"), ("loading/ma_return", "MA return"),
              ("loading/position_error_m", "position error [m]"), ("loading/mpa_reward", "MPA reward l*s")]


def read_scalars(tb_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """All scalar series of a TensorBoard log directory: tag -> (steps, values), in step order."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    out: dict[str, list] = {}
    # One file per (resumed) process, in time order. A resumed process's writer starts its file with a session
    # start at the checkpoint's step P (SummaryWriter(purge_step=P), hrl/trainer.py): the earlier files' events
    # after P are a killed run's steps past its last checkpoint and are dropped; the event at P itself is the
    # checkpointed loading and is kept (TensorBoard's own display drops it too: it purges steps >= P). Files
    # without a session start (older logs): a later file's first step of a tag orphans the earlier events at or
    # after it.
    files = sorted(Path(tb_dir).glob("events.out.tfevents.*"), key=lambda f: (int(f.name.split(".")[3]), f.name))
    for f in files:
        purge = _session_start_step(f)
        if purge is not None:
            out = {tag: [sv for sv in ev if sv[0] <= purge] for tag, ev in out.items()}
        acc = EventAccumulator(str(f), size_guidance={"scalars": 0})
        acc.Reload()
        for tag in acc.Tags().get("scalars", []):
            ev = [(e.step, e.value) for e in acc.Scalars(tag)]
            if ev:
                first = min(sv[0] for sv in ev)
                out[tag] = [sv for sv in out.get(tag, []) if sv[0] < first] + ev
    res = {}
    for tag, ev in out.items():
        ev.sort(key=lambda sv: sv[0])
        res[tag] = (np.array([s for s, _ in ev]), np.array([v for _, v in ev], dtype=float))
    return res


def _session_start_step(path: Path) -> int | None:
    """The step of the session start that a resumed SummaryWriter(purge_step=P) writes first, or None."""
    from tensorboard.backend.event_processing import event_file_loader
    for i, e in enumerate(event_file_loader.EventFileLoader(str(path)).Load()):
        if e.HasField("session_log") and e.session_log.status == e.session_log.START:
            return int(e.step)
        if i > 8:  # it comes right after the file version
            return None
    return None


def _rolling(v: np.ndarray, n: int) -> np.ndarray:
    if len(v) < 2:
        return v
    n = max(1, min(n, len(v)))
    c = np.cumsum(np.insert(v, 0, 0.0))
    head = c[1:n] / np.arange(1, n)
    return np.concatenate([head, (c[n:] - c[:-n]) / n])


def plot_curve(scalars: dict, path: Path, title: str, window: int = 10) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    tags = [(t, lab) for t, lab in CURVE_TAGS if t in scalars and len(scalars[t][1])]
    bc = scalars.get("pretrain/loss/bc")
    n = len(tags) + (bc is not None)
    if n == 0:
        raise ValueError("the run's TensorBoard log holds no loading curves yet")
    cols = 2
    rows = (n + 1) // 2
    fig, axes = plt.subplots(rows, cols, figsize=(10, 2.8 * rows), squeeze=False)
    for ax, (tag, lab) in zip(axes.flat, tags):
        _, v = scalars[tag]
        k = np.arange(1, len(v) + 1)
        ax.plot(k, v, ".", ms=3, alpha=0.4, label="per loading")
        ax.plot(k, _rolling(v, window), "-", lw=1.8, label=f"mean of {window}")
        ax.set_xlabel("training loading")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    if bc is not None:
        ax = axes.flat[len(tags)]
        ax.semilogy(bc[0], bc[1])
        ax.set_xlabel("pre-training update")
        ax.set_ylabel("behaviour-cloning loss")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def export(run_dir: str | Path, model_dir: str | Path, title: str | None = None, sessions: int | None = None,
           last: int = 20, snapshot: int | None = None, with_log: bool = False, snapshot_stride: int = 1,
           keep_buffers_upto: int = 0) -> dict:
    """`keep_buffers_upto`: replay/prior buffers holding at most this many transitions stay in resume.pt (e.g. an
    MPA's few demonstration loadings, which a resume cannot collect again); larger ones are dropped."""
    run, out = Path(run_dir), Path(model_dir)
    last_ckpt = run / "checkpoints" / "last.pt"
    if not last_ckpt.is_file():
        raise FileNotFoundError(f"{run} has no checkpoints/last.pt (not a training run, or not checkpointed yet)")
    state = ckpt.load(last_ckpt)
    policies = sorted(run.glob("*_policy.pt"))
    if not policies:
        raise FileNotFoundError(f"{run} holds no *_policy.pt")
    # the acting policies: the run's last ones, or its snapshots at loading `snapshot` (every policy the run has)
    acting = {p.name: p for p in policies}
    if snapshot is not None:
        acting = {p.name: run / "snapshots" / p.name.replace(".pt", f"_L{snapshot}.pt") for p in policies}
        missing = [str(p) for p in acting.values() if not p.is_file()]
        if missing:
            have = sorted({int(m.group(1)) for f in (run / "snapshots").glob("*_policy_L*.pt")
                           if (m := re.search(r"_L(\d+)\.pt$", f.name))})
            raise FileNotFoundError(f"{run}: no snapshot at loading {snapshot} ({', '.join(missing)} missing); "
                                    f"snapshots at {have or 'none'}")
    out.mkdir(parents=True, exist_ok=True)
    for name, p in acting.items():
        shutil.copy2(p, out / name)
    light = dict(state)
    def small(v) -> bool:
        return isinstance(v, dict) and int(v.get("size", 1 << 62)) <= keep_buffers_upto

    light["agents"] = {k: {kk: vv for kk, vv in a.items() if kk not in ("buffer", "prior") or small(vv)}
                       for k, a in state["agents"].items()}
    ckpt.atomic_save(light, out / "resume.pt")
    if (run / "config.yaml").is_file():
        shutil.copy2(run / "config.yaml", out / "config.yaml")
    c = state["counters"]
    scalars = read_scalars(run / "tb") if (run / "tb").is_dir() else {}
    # the shipped state is the checkpoint's: drop what a process logged after it and did not checkpoint
    # (tags on the environment-step axis; the pre-training and DAgger tags have their own axes)
    scalars = {t: ((st[st <= c["steps"]], v[st <= c["steps"]]) if not t.startswith(("pretrain", "mpa_pretrain", "dagger"))
                   else (st, v)) for t, (st, v) in scalars.items()}
    info = {"run_dir": str(run), "env_steps": int(c["steps"]), "loadings": int(c["loadings"]),
            "ma_updates": int(c.get("ma_updates", 0)), "mpa_updates": int(c.get("mpa_updates", 0)),
            "pretrain_updates": int(c.get("pretrain_updates", 0)),
            "prior_loadings": int(state["config"].get("prior_loadings", 0) or 0),
            "wall_hours": c["wall_s"] / 3600.0, "cpu_hours": (c["cpu_s"] + c.get("ray_worker_cpu_s", 0.0)) / 3600.0,
            "policy_loading": int(snapshot if snapshot is not None else c["loadings"]),  # the acting policies' loading
            "sessions": int(sessions if sessions is not None else 1),   # working sessions (given by --sessions)
            "processes": int(c.get("sessions", 1)),  # train() calls: the first start and every --resume
            "note": "wall/CPU hours cover this run only (an init_ma/init_mpa run's predecessors are in their own "
                    "info.json); prior (ALC) loadings are not counted in env_steps"}
    for tag, name in (("loading/mass_t", "mass_t"), ("loading/failure", "failure"), ("loading/energy_MJ", "energy_MJ")):
        if tag in scalars and len(scalars[tag][1]):
            info[f"last{last}_{name}_mean"] = float(np.mean(scalars[tag][1][-last:]))
    (out / "info.json").write_text(json.dumps(info, indent=2) + "\n")
    if scalars:
        plot_curve(scalars, out / "curve.png", title or out.name)
    if with_log:
        for f in sorted((run / "snapshots").glob("*_policy_L*.pt")):
            m = re.search(r"_L(\d+)\.pt$", f.name)
            if m and int(m.group(1)) % snapshot_stride == 0:
                (out / "snapshots").mkdir(exist_ok=True)
                shutil.copy2(f, out / "snapshots" / f.name)
        if (run / "tb").is_dir():
            shutil.rmtree(out / "tb", ignore_errors=True)
            shutil.copytree(run / "tb", out / "tb")
    return info


#: what a checkpoint's agent state holds beyond its policy file (hrl.sac.SAC.state_dict vs policy_state)
_TRAINING_ONLY = ("critics", "critic_targets", "actor_opt", "critic_opt", "log_alpha", "alpha_opt", "n_updates",
                  "rng", "normalizer_frozen", "buffer", "prior")


def unpack(model_dir: str | Path, run_dir: str | Path) -> dict:
    """Rebuild RUN_DIR from a model directory written by `export`: checkpoints/last.pt (resume.pt: no replay
    buffers), the last policies (<agent>_policy.pt, from the checkpoint, whichever policy the model acts with),
    snapshots/, tb/ and config.yaml where the model has them, and summary.json. An existing run is never
    overwritten. Returns the summary."""
    model, run = Path(model_dir), Path(run_dir)
    if not (model / "resume.pt").is_file():
        raise FileNotFoundError(f"{model} has no resume.pt (not written by `lhd export`)")
    if (run / "checkpoints" / "last.pt").exists():
        raise FileExistsError(f"{run} already holds a checkpoint; not overwritten")
    state = ckpt.load(model / "resume.pt")
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    shutil.copy2(model / "resume.pt", run / "checkpoints" / "last.pt")
    for name, a in state["agents"].items():
        pol = {"kind": "sac_policy", "agent": name, **{k: v for k, v in a.items() if k not in _TRAINING_ONLY}}
        ckpt.atomic_save(pol, run / f"{name}_policy.pt")
    for sub in ("snapshots", "tb"):
        if (model / sub).is_dir():
            shutil.copytree(model / sub, run / sub, dirs_exist_ok=True)
    if (model / "config.yaml").is_file():
        shutil.copy2(model / "config.yaml", run / "config.yaml")
    c = state["counters"]
    summary = {**c, "cpu_hours": (c["cpu_s"] + c.get("ray_worker_cpu_s", 0.0)) / 3600.0,
               "recent_returns": list(state.get("returns", []))[-20:], "unpacked_from": str(model)}
    (run / "summary.json").write_text(json.dumps(summary, indent=1, default=float))
    return summary


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd export", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir")
    p.add_argument("model_dir")
    p.add_argument("--title")
    p.add_argument("--sessions", type=int, help="working sessions the run took (default 1; the run itself counts "
                   "its processes: the first start and every --resume)")
    p.add_argument("--snapshot", type=int, metavar="N", help="ship the policies of the run's snapshot at loading N "
                   "(snapshots/*_policy_LN.pt) as the acting ones; resume.pt stays the last checkpoint")
    a = p.parse_args(argv)
    try:
        info = export(a.run_dir, a.model_dir, a.title, a.sessions, snapshot=a.snapshot)
    except (FileNotFoundError, ValueError) as e:
        print(f"lhd export: {e}", file=sys.stderr)
        return 2
    print(json.dumps(info))
    return 0
