"""`lhd eval`: the paper's evaluation protocol, the same for every controller.

Sequences of `loadings_per_pile` (20) consecutive loadings, cycling through the initial piles (convex,
concave, left-skewed, right-skewed); the pile is reset at the start of every sequence, at the upper-limit
density (2900 kg/m^3); repeated to N loadings (953 by default, so the last sequence is partial).
Every loading's record is appended to `out_dir/loadings.jsonl` (flushed and fsynced) as soon as it ends;
a rerun with the same settings resumes: complete sequences are kept, a sequence cut short is run again
from its fresh pile (the pile state itself is not saved). Seeds depend on the loading index only.
The plan (`protocol_plan`: one item per sequence) and its ledger (`Ledger`) are shared by the two executors: this
module's, in order in one world, and Ray's (`--ray`, hrl/distributed.py: sequences on parallel workers, merged back
in plan order through `loadings.ahead.jsonl`; docs/ray.md).

Outputs: metrics.md and metrics.csv (all / completed loadings: mass, productivity, energy, position error,
failure %), summary.json, and the figures mass_scatter.png (mass vs duration and vs energy),
mass_by_sequence.png (box plot over the position in the sequence of 20) and positions_per_pile.png
(chosen-position histograms per initial pile).
"""
from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hrl.config import EvalConfig
from hrl.controllers import load_loading_controller, load_position_controller
from hrl.envs import check_loading_env, loading_record, make_env, observe_only, target_range

META_KEYS = ("ma", "positions", "loadings_per_pile", "piles", "density", "seed", "env")


def _meta(cfg: EvalConfig) -> dict:
    return {"ma": cfg.ma, "positions": cfg.positions, "loadings_per_pile": cfg.loadings_per_pile,
            "piles": list(cfg.piles), "density": cfg.density, "seed": cfg.seed,
            "env": {"id": cfg.env.id, "kwargs": dict(cfg.env.kwargs)}}


def _read_records(path: Path, stop_at_torn: bool = True) -> list[dict]:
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
                    if stop_at_torn:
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


def _append(path: Path, recs: list[dict]) -> None:
    """Append records in one write, flushed and fsynced."""
    with open(path, "a") as f:
        f.write("".join(json.dumps(r) + "\n" for r in recs))
        f.flush()
        os.fsync(f.fileno())


# ---- the plan: one list of sequences, run by either executor (here in order, or on Ray: hrl/distributed.py) ---
@dataclass(frozen=True)
class PlanItem:
    """One sequence of the protocol: consecutive loadings `first`..`stop - 1` on a fresh `pile`. The unit of work:
    the pile evolves over the sequence, so its loadings run in order in one world, and a sequence cut short (a
    killed run or worker) is run again from its fresh pile (the pile state itself is not saved)."""
    sequence: int
    pile: str
    first: int
    stop: int
    pile_seed: int
    position_seed: int

    @property
    def indices(self) -> range:
        return range(self.first, self.stop)


def protocol_plan(cfg: EvalConfig) -> list[PlanItem]:
    """The sequences of the evaluation, in plan order. Seeds depend on the sequence and loading index only."""
    L, N = cfg.loadings_per_pile, cfg.loadings
    return [PlanItem(s, cfg.piles[s % len(cfg.piles)], s * L, min(N, (s + 1) * L), cfg.seed * 100_003 + s,
                     cfg.seed * 7_919 + s) for s in range(-(-N // L))]


def loading_seed(cfg: EvalConfig, i: int) -> int:
    return (cfg.seed * 1_000_003 + i) % 2**31


class EvalSession:
    """One world with its controllers (the serial run's, or one Ray worker's), running plan items."""

    def __init__(self, cfg: EvalConfig, recorder=None):
        self.cfg, self.recorder = cfg, recorder
        self.env = make_env(cfg.env)
        try:
            check_loading_env(self.env)
            self.yrange = target_range(self.env, cfg.target_y_range)
            self.ma = load_loading_controller(cfg.ma, cfg.device)
            self.pos = load_position_controller(cfg.positions, self.yrange, cfg.device)
            # an env that can leave observation parts unrendered skips those the MA never reads (the ALC reads
            # none); a recording keeps them all (it stores the MA's depth image)
            keys = getattr(self.ma, "observation_keys", None)
            if keys is not None and recorder is None:
                observe_only(self.env, keys)
        except Exception:
            self.env.close()
            raise

    def run(self, item: PlanItem):
        """Yield the records of the item's loadings, one as each loading ends."""
        cfg, env, ma, pos, recorder = self.cfg, self.env, self.ma, self.pos, self.recorder
        env.unwrapped.reset_pile(pile_shape=item.pile, max_generation=0, density=cfg.density, seed=item.pile_seed)
        if hasattr(pos, "seed"):
            pos.seed(item.position_seed)
        for i in item.indices:
            k = i - item.first
            if hasattr(pos, "bind"):
                pos.bind(env)
            # the pile image (the MPA camera's render) only for a controller that looks at it
            image = env.unwrapped.position_observation() if getattr(pos, "reads_image", True) else None
            y = float(pos.choose_position(image))
            obs, info = env.reset(seed=loading_seed(cfg, i), options={"target_y": y})
            if hasattr(ma, "bind"):
                ma.bind(env)
            ma.reset(y)
            if recorder is not None:  # lhd_taichi.recording.LoadingRecorder (`lhd eval --record`)
                recorder.begin(env, i, pile=item.pile, target_y=y, ma=cfg.ma, positions=cfg.positions)
            done, steps, info = False, 0, {}
            while not done:
                act = np.asarray(ma.act(obs), np.float32)
                if recorder is not None:
                    recorder.step(env, act, obs, info)
                obs, _, term, trunc, info = env.step(act)
                done, steps = bool(term or trunc), steps + 1
            rec = loading_record(info, term, trunc)
            rec.update(index=i, sequence=item.sequence, position_in_sequence=k + 1, pile=item.pile, target_y=y,
                       steps=steps)
            if recorder is not None:
                rec["recording"] = str(recorder.end(rec))
            yield rec

    def close(self):
        self.env.close()


class Ledger:
    """The records of an evaluation on disk, in plan order, and what is left to run.

    `loadings.jsonl` holds the records of the plan's first loadings in plan order (appended and fsynced as
    they end). A sequence that completes while an earlier one is still running (the Ray executor) goes to
    `loadings.ahead.jsonl` first (one fsynced write per sequence) and moves into `loadings.jsonl` as soon as
    the sequences before it are there; a killed run keeps both, and a restarted one (either executor) runs only
    the sequences found in neither. `eval_log.jsonl` gets one line per sequence run (executor, worker, time)."""

    def __init__(self, cfg: EvalConfig):
        self.cfg = cfg
        out = self.out = Path(cfg.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        meta_path = out / "eval_meta.json"
        self.path, self.ahead_path, self.log_path = out / "loadings.jsonl", out / "loadings.ahead.jsonl", out / "eval_log.jsonl"
        meta = _meta(cfg)
        if meta_path.exists():
            old = json.loads(meta_path.read_text())
            diff = [k for k in META_KEYS if old.get(k) != meta.get(k)]
            if diff:
                raise ValueError(f"{out} holds an evaluation with different {diff}; use another --out "
                                 f"(nothing was changed there)")
        else:
            meta_path.write_text(json.dumps(meta, indent=1))
        self.plan = protocol_plan(cfg)
        recs = _read_records(self.path)
        L, N = cfg.loadings_per_pile, cfg.loadings
        keep = len(recs) if len(recs) >= N else (len(recs) // L) * L
        if keep != len(recs) or (self.path.exists() and len(recs) != sum(1 for _ in open(self.path))):
            _rewrite(self.path, recs[:keep])
        self.recs = recs[:keep]
        self.ahead: dict[int, list[dict]] = {}
        by_seq: dict[int, dict[int, dict]] = {}
        for r in _read_records(self.ahead_path, stop_at_torn=False):
            by_seq.setdefault(int(r.get("sequence", -1)), {})[int(r.get("index", -1))] = r
        for item in self.plan:
            got = by_seq.get(item.sequence, {})
            if item.first >= len(self.recs) and all(i in got for i in item.indices):
                self.ahead[item.sequence] = [got[i] for i in item.indices]
        self.drain()

    @property
    def complete(self) -> bool:
        return len(self.recs) >= self.cfg.loadings

    def next_sequence(self) -> int:
        return len(self.recs) // self.cfg.loadings_per_pile if not self.complete else len(self.plan)

    def todo(self) -> list[PlanItem]:
        """The plan items still to run, in plan order."""
        n = self.next_sequence()
        return [it for it in self.plan[n:] if it.sequence not in self.ahead]

    def append(self, rec: dict) -> None:
        """One record of the next sequence in plan order (the serial executor, as each loading ends)."""
        assert rec["sequence"] == self.next_sequence(), (rec["sequence"], self.next_sequence())
        _append(self.path, [rec])
        self.recs.append(rec)

    def commit(self, item: PlanItem, recs: list[dict]) -> None:
        """A whole sequence's records (the Ray executor, in any order)."""
        if [r["index"] for r in recs] != list(item.indices):
            raise ValueError(f"sequence {item.sequence}: records for loadings {[r['index'] for r in recs]}, "
                             f"expected {list(item.indices)}")
        if item.sequence == self.next_sequence():
            _append(self.path, recs)
            self.recs.extend(recs)
        else:
            _append(self.ahead_path, recs)
            self.ahead[item.sequence] = list(recs)
        self.drain()

    def drain(self) -> None:
        """Move the sequences of the ahead file that now follow the plan-order records into loadings.jsonl."""
        while not self.complete and self.next_sequence() in self.ahead:
            recs = self.ahead.pop(self.next_sequence())
            _append(self.path, recs)
            self.recs.extend(recs)
        if not self.ahead and self.ahead_path.exists():
            self.ahead_path.unlink()

    def log(self, item: PlanItem, **kw) -> None:
        _append(self.log_path, [{"sequence": item.sequence, "loadings": len(item.indices), **kw}])


def run_protocol(cfg: EvalConfig, recorder=None, ray=None) -> list[dict]:
    """Run (or resume) the evaluation; the records in plan order. `ray`: None runs here, in order; else the
    options of hrl.distributed.run_eval_on_ray (e.g. {"address": "auto", "workers": 2})."""
    ledger = Ledger(cfg)
    if not ledger.complete and ledger.todo():
        if ray is not None:
            from hrl.distributed import run_eval_on_ray
            run_eval_on_ray(cfg, ledger, recorder=recorder, **dict(ray))
        else:
            _run_serial(cfg, ledger, recorder)
    if not ledger.complete:  # pragma: no cover - an executor returned without finishing
        raise RuntimeError(f"{cfg.out_dir}: the evaluation stopped at {len(ledger.recs)} of {cfg.loadings} loadings")
    return ledger.recs[:cfg.loadings]


def _run_serial(cfg: EvalConfig, ledger: Ledger, recorder=None) -> None:
    import socket
    import time
    session = EvalSession(cfg, recorder)
    bar = None
    if cfg.progress:
        from tqdm import tqdm
        bar = tqdm(total=cfg.loadings, initial=len(ledger.recs) + sum(map(len, ledger.ahead.values())),
                   unit="loading", dynamic_ncols=True, leave=False)
    try:
        for item in ledger.todo():
            t0, c0 = time.perf_counter(), time.process_time()
            for rec in session.run(item):
                ledger.append(rec)
                if bar is not None:
                    bar.update(1)
            ledger.log(item, executor="serial", worker=f"{socket.gethostname()}:{os.getpid()}",
                       wall_s=round(time.perf_counter() - t0, 3), cpu_s=round(time.process_time() - c0, 3))
            ledger.drain()
    finally:
        if bar is not None:
            bar.close()
        session.close()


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


def evaluate(cfg: EvalConfig, recorder=None, ray=None) -> dict:
    recs = run_protocol(cfg, recorder, ray)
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
