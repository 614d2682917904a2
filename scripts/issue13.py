#!/usr/bin/env python
"""Issue 13's remaining work (the reproduction's table) as two lanes of resumable steps, one per core.

Every step is an idempotent `lhd` command: a training run that has spent its budget exits at once, an
evaluation directory that holds its loadings is resumed or left as it is. So a session starts (or
restarts) everything with one command, and a cut session loses at most a few loadings of each job:

    nohup .venv/bin/python scripts/issue13.py > runs/issue13.log 2>&1 &
    .venv/bin/python scripts/issue13.py --plan       # the steps and which are done, nothing run

Lane 1, the critical path: A2 (the MPA over B's MA), A (stage 3: both learning), the choice of A's
snapshot, A's 953-loading protocol. Lane 2: C, the choices of B and C, their protocols. Then each lane takes
the next of the steps that depend on nothing (the tuned ALC's and the untuned ALC's protocols), so neither
core idles while the other has two protocols to go.

**The choice among snapshots** (the last checkpoint is not always the best: docs/results.md, B). For each of
B, C and A the snapshots at about 56, 74, 87 and 100 % of its run (where B's were: loadings 325, 425, 500
and 575 of 577) are evaluated on 40 validation loadings (seed 777, apart from the protocol's 12345; random
targets, A with its own MPA), and the one with the highest mean loaded mass is taken, before any protocol
loading of it is run. `runs/table/chosen.json` records the choice and every candidate's figures.
Each step's output goes to runs/issue13/<step>.log.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RUNS = ROOT / "runs"
LOGS = RUNS / "issue13"
CHOSEN = RUNS / "table" / "chosen.json"
LHD = [sys.executable, "-m", "lhd_taichi.cli"]
FRACTIONS = (0.56, 0.74, 0.87, 1.0)
VALIDATION = ["--loadings", "40", "--seed", "777", "--no-progress"]
ENV = {"LHD_TI_THREADS": "1", "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg",
       "TI_OFFLINE_CACHE_FILE_PATH": str(ROOT / ".cache" / "taichi"),
       # Ray's workers at nice 0 (its default 15 starves them beside the other lane; the world's hrl/distributed.py
       # predates main's fix)
       "RAY_worker_niceness": "0"}
#: Lane 1's evaluations (A's choice and protocol) run their pile sequences in two Ray workers: records equal to the
#: serial executor's bit for bit (docs/ray.md; checked again 18 Dec on 2 loadings of A's snapshot with its MPA),
#: resumed by sequence. While lane 2 runs they share the cores three ways; once it is done they have both, so A's
#: protocol, the critical path, does not stay on one core.
RAY = ["--ray", "--ray-workers", "2"]
#: Every row of the table runs on one world: the soil, vehicle and coupling code of this commit (B's and C's
#: training and protocols, A2, A and the ALCs' protocols). The steps run from a git worktree of it beside the
#: checkout (its runs/ and .cache/ are links to the checkout's), so the checkout's code can move on meanwhile.
WORLD_COMMIT = "bea133ec5acdd91ebf504dd3166f2c48e4777c3e"
WORLD = ROOT.parent / f"{ROOT.name}-world13"

_children: set[subprocess.Popen] = set()
_lock = threading.Lock()


def log(msg: str) -> None:
    with _lock:
        print(time.strftime("%H:%M:%S"), msg, flush=True)


def _others_running(key: str) -> list[int]:
    """PIDs of other processes running an `lhd` command on `key` (a training config or an output directory)."""
    pids = []
    for d in Path("/proc").glob("[0-9]*"):
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [w.decode(errors="replace") for w in cmd if w]
        if int(d.name) != os.getpid() and any("lhd" in w for w in words[:3]) and key in words:
            pids.append(int(d.name))
    return pids


def ensure_world() -> Path:
    """The worktree of WORLD_COMMIT the steps run in (made if missing, e.g. on a fresh machine)."""
    if not (WORLD / ".git").exists():
        subprocess.run(["git", "worktree", "prune"], cwd=ROOT, check=True)
        subprocess.run(["git", "worktree", "add", "--detach", str(WORLD), WORLD_COMMIT], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=WORLD, check=True, capture_output=True, text=True)
    if head.stdout.strip() != WORLD_COMMIT:
        raise RuntimeError(f"{WORLD} is at {head.stdout.strip()}, not the table's world {WORLD_COMMIT}")
    for name in ("runs", ".cache"):
        (ROOT / name).mkdir(exist_ok=True)
        link = WORLD / name
        if not link.is_symlink():
            if link.exists():
                raise RuntimeError(f"{link} exists and is not a link to {ROOT / name}")
            link.symlink_to(ROOT / name, target_is_directory=True)
    return WORLD


def run(name: str, args: list[str]) -> None:
    """Run one `lhd` step to its end (its output appended to runs/issue13/<name>.log); raise if it fails. A
    step already running outside this script (the same training config or output directory) is waited for,
    then run again here (it then finds its work done, or resumes it)."""
    LOGS.mkdir(parents=True, exist_ok=True)
    key = args[args.index("--out") + 1] if "--out" in args else args[1]
    waited = 0
    while pids := _others_running(key):
        if waited % 30 == 0:  # once, then every half hour
            log(f"{name}: waiting for process {pids} on {key}")
        time.sleep(60)
        waited += 1
    log(f"{name}: lhd {' '.join(args)}")
    t = time.time()
    with open(LOGS / f"{name}.log", "a") as f:
        # cwd: the world's worktree, whose packages `python -m` imports (the checkout's come after them)
        p = subprocess.Popen(LHD + args, cwd=ensure_world(), stdout=f, stderr=subprocess.STDOUT,
                             env={**os.environ, **ENV})
        with _lock:
            _children.add(p)
        rc = p.wait()
        with _lock:
            _children.discard(p)
    if rc != 0:
        raise RuntimeError(f"{name} failed (exit {rc}); see {LOGS / (name + '.log')}")
    log(f"{name}: done in {time.time() - t:.0f} s")


def train(cfg: str) -> tuple[str, list[str]] | None:
    """The training step of a config, or None when its run has spent its budget (a run unpacked from its model
    directory on a fresh machine is not started again: a resume would first refill its RLPD prior buffer)."""
    import yaml
    c = yaml.safe_load((ROOT / cfg).read_text()) if (ROOT / cfg).is_file() else {}  # lhd names a missing one
    s = RUNS.parent / c.get("out_dir", "-") / "summary.json"
    st = json.loads(s.read_text()) if s.exists() else {}
    if st and ((c.get("max_cpu_hours") and st.get("cpu_hours", 0) >= c["max_cpu_hours"])
               or (c.get("total_loadings") and st.get("loadings", 0) >= c["total_loadings"])):
        log(f"train_{Path(cfg).stem}: done ({st.get('loadings')} loadings, {st.get('cpu_hours', 0):.2f} CPU-h)")
        return None
    return f"train_{Path(cfg).stem}", ["train", cfg, "--resume", "--no-progress"]


def run_training(cfg: str) -> None:
    step = train(cfg)
    if step is not None:
        run(*step)


def snapshots(run_dir: str, fractions=FRACTIONS) -> list[int]:
    """The snapshot loadings (multiples of the run's snapshot interval) nearest to the fractions of its run."""
    have = sorted(int(m.group(1)) for p in (RUNS.parent / run_dir / "snapshots").glob("ma_policy_L*.pt")
                  if (m := re.match(r"ma_policy_L(\d+)\.pt", p.name)))
    if not have:
        raise RuntimeError(f"{run_dir}: no snapshots")
    return sorted({min(have, key=lambda n: abs(n - f * have[-1])) for f in fractions})


def ma_spec(run_dir: str, n: int) -> list[str]:
    return ["--ma", f"sac:{run_dir}/snapshots/ma_policy_L{n}.pt"]


def positions(run_dir: str, n: int, mpa: bool) -> list[str]:
    return ["--positions", f"mpa:{run_dir}/snapshots/mpa_policy_L{n}.pt" if mpa else "random"]


def _jsonl(path: Path) -> list[dict]:
    """The records of a JSON-lines file (none if it is absent)."""
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()] if path.exists() else []


def _chosen() -> dict:
    """The snapshot choices made so far (runs/table/chosen.json)."""
    return json.loads(CHOSEN.read_text()) if CHOSEN.exists() else {}


def mean_mass(eval_dir: Path) -> tuple[float, float, int]:
    recs = _jsonl(eval_dir / "loadings.jsonl")
    m = np.array([r["mass"] for r in recs]) / 1e3
    t = np.array([r["mass"] / max(r["duration"], 1e-9) for r in recs]) / 1e3
    return float(m.mean()), float(t.mean()), len(recs)


def choose(name: str, run_dir: str, mpa: bool = False, extra: tuple = ()) -> dict:
    """Evaluate the candidate snapshots on the validation loadings and record the one of highest mean mass."""
    chosen = _chosen()
    if name in chosen:
        return chosen[name]
    cands = {}
    for n in snapshots(run_dir):
        out = f"runs/val40/{name}_L{n}"
        run(f"val_{name}_L{n}", ["eval", "configs/eval.yaml", *ma_spec(run_dir, n), *positions(run_dir, n, mpa), *extra,
                                 *VALIDATION, "--out", out])
        mass, tps, k = mean_mass(ROOT / out)
        cands[n] = {"mass_t": round(mass, 4), "t_per_s": round(tps, 4), "loadings": k, "dir": out}
    best = max(cands, key=lambda n: cands[n]["mass_t"])
    rec = {"loading": best, "ma": f"sac:{run_dir}/snapshots/ma_policy_L{best}.pt",
           "positions": positions(run_dir, best, mpa)[1], "criterion": "highest mean mass, 40 validation loadings",
           "candidates": cands}
    chosen = _chosen()
    chosen[name] = rec
    CHOSEN.parent.mkdir(parents=True, exist_ok=True)
    CHOSEN.write_text(json.dumps(chosen, indent=1))
    log(f"chose {name}: loading {best} of {sorted(cands)} ({cands[best]['mass_t']:.2f} t on validation)")
    return rec


def protocol(name: str, ma: str, pos: str, extra: tuple = ()) -> tuple[str, list[str]]:
    return f"protocol_{name}", ["eval", "configs/eval.yaml", "--ma", ma, "--positions", pos, "--no-progress", *extra,
                                "--out", f"runs/table/{name}"]


#: steps that depend on nothing: whichever lane is free first takes the next (both cores busy to the end)
SHARED = [("alc_tuned_random", "alc:configs/alc_tuned.yaml"), ("alc_random", "alc:configs/alc.yaml")]
_shared_left = list(SHARED)


def take_shared() -> None:
    """Run the shared steps not yet taken by the other lane, one at a time."""
    while True:
        with _lock:
            if not _shared_left:
                return
            name, ma = _shared_left.pop(0)
        run(*protocol(name, ma, "random"))


def lane1() -> None:
    run_training("configs/repro_A2.yaml")
    run_training("configs/repro_A.yaml")
    a = choose("A", "runs/repro_A", mpa=True, extra=tuple(RAY))
    run(*protocol("A", a["ma"], a["positions"], extra=tuple(RAY)))
    take_shared()


def lane2() -> None:
    run_training("configs/repro_C.yaml")
    for name, run_dir in (("B", "runs/repro_B"), ("C", "runs/repro_C")):
        c = choose(name, run_dir)
        run(*protocol(name, c["ma"], "random"))
    take_shared()


def plan() -> None:
    """What each lane will do, and where each run stands (nothing is started)."""
    for cfg in ("configs/repro_A2.yaml", "configs/repro_A.yaml", "configs/repro_C.yaml"):
        s = RUNS.parent / "runs" / Path(cfg).stem / "summary.json"
        st = json.loads(s.read_text()) if s.exists() else {}
        print(f"{cfg}: {st.get('loadings', 0)} loadings, {st.get('cpu_hours', 0):.2f} CPU-h")
    chosen = _chosen()
    for name in ("A", "B", "C"):
        print(f"choice {name}: {chosen[name]['loading'] if name in chosen else 'not yet'}")
    for d in sorted((RUNS / "table").glob("*/loadings.jsonl")):
        n = sum(1 for _ in d.open())
        c = _eval_cost(d.parent)
        rate = c["wall_h"] * 3600 / c["loadings"] if c["loadings"] else float("nan")
        print(f"protocol {d.parent.name}: {n} of 953 loadings, {rate:.1f} s a loading so far "
              f"(about {max(953 - n, 0) * rate / 3600:.1f} h to go on its core)")


# ---- what must survive a fresh machine ------------------------------------------------------------------------
#: the evaluations' records are small text and the table's raw data: committed under docs/data/table13 at every
#: stop (`--save`), and copied back into runs/ by the next start if runs/ lost them (a fresh machine)
SAVED = ROOT / "docs" / "data" / "table13"
RECORD_FILES = ("eval_meta.json", "loadings.jsonl", "eval_log.jsonl")


def _eval_dirs() -> list[tuple[Path, Path]]:
    """(runs directory, saved directory) of every protocol and validation evaluation, here or saved."""
    pairs = {}
    for group in ("table", "val40"):
        for d in sorted((RUNS / group).glob("*/eval_meta.json")) + sorted((SAVED / group).glob("*/eval_meta.json")):
            pairs[d.parent.name, group] = (RUNS / group / d.parent.name, SAVED / group / d.parent.name)
    return list(pairs.values())


def _copy_records(src: Path, dst: Path) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    for f in RECORD_FILES:
        if (src / f).exists():
            shutil.copy2(src / f, dst / f)


#: training runs saved mid-way (`lhd export --with-log` into SAVED/train/<name>): the run directory and the stride of
#: the snapshots kept (A's are its candidates; A2's are not needed, only its last state, which A starts from)
TRAIN_SAVED = {"repro_A2": 10**9, "repro_A": 50}
#: finished runs shipped as models/ (`lhd export`): a fresh machine unpacks them (no TensorBoard log)
SHIPPED = {"repro_B": "models/B", "repro_C": "models/C"}


def save() -> list[Path]:
    """Copy every evaluation's records from runs/ to docs/data/table13 (to commit), and the state of each training
    run in TRAIN_SAVED (its checkpoint without buffers, the kept snapshots, its TensorBoard log)."""
    sys.path.insert(0, str(ROOT))
    from hrl.export import export
    done = []
    for name, stride in TRAIN_SAVED.items():
        if (RUNS / name / "checkpoints" / "last.pt").exists():
            dst = SAVED / "train" / name
            shutil.rmtree(dst, ignore_errors=True)
            # A2's MPA prior (the edge rule's 10 demonstration loadings) is kept: a resume cannot collect it again
            export(RUNS / name, dst, with_log=True, snapshot_stride=stride, keep_buffers_upto=100)
            done.append(dst)
    for src, dst in _eval_dirs():
        if (src / "eval_meta.json").exists():
            _copy_records(src, dst)
            done.append(dst)
    if CHOSEN.exists():
        SAVED.mkdir(parents=True, exist_ok=True)
        shutil.copy2(CHOSEN, SAVED / CHOSEN.name)
        done.append(SAVED / CHOSEN.name)
    return done


def restore() -> list[Path]:
    """Copy saved records back where runs/ has no such evaluation (`lhd eval` then resumes from them), and unpack
    the training runs runs/ lacks from their saved or shipped state (`lhd train --resume` continues them with empty
    replay buffers; docs/results.md names where a run was so resumed)."""
    sys.path.insert(0, str(ROOT))
    from hrl.export import unpack
    done = []
    for name, src in [(n, SAVED / "train" / n) for n in TRAIN_SAVED] + [(n, ROOT / m) for n, m in SHIPPED.items()]:
        if not (RUNS / name / "checkpoints" / "last.pt").exists() and (src / "resume.pt").exists():
            st = unpack(src, RUNS / name)
            done.append(RUNS / name)
            log(f"unpacked runs/{name} from {src.relative_to(ROOT)} ({st['loadings']} loadings, "
                f"{st['cpu_hours']:.2f} CPU-h; replay buffers empty)")
    for dst, src in _eval_dirs():
        if not (dst / "eval_meta.json").exists() and (src / "eval_meta.json").exists():
            _copy_records(src, dst)
            done.append(dst)
            log(f"restored {dst.relative_to(ROOT)} from {src.relative_to(ROOT)}")
    if not CHOSEN.exists() and (SAVED / CHOSEN.name).exists():
        CHOSEN.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(SAVED / CHOSEN.name, CHOSEN)
        done.append(CHOSEN)
    return done


# ---- the report -----------------------------------------------------------------------------------------------
#: the table's rows: (name in the table, protocol directory under runs/table)
TABLE = [("A", "A"), ("B", "B"), ("C", "C"), ("ALC", "alc_tuned_random"), ("ALC0", "alc_random")]
#: the training runs: (label, run directory); A's stage 3 starts from A2's MPA and B's MA
TRAINING = [("B", "runs/repro_B"), ("C", "runs/repro_C"), ("A2 (MPA over B)", "runs/repro_A2"),
            ("A (stage 3)", "runs/repro_A")]


def _eval_cost(d: Path) -> dict:
    """Sequences, loadings and wall/CPU seconds of an evaluation directory (eval_log.jsonl; sequences logged before
    CPU seconds were recorded, 18 Dec, count as unknown)."""
    log = _jsonl(d / "eval_log.jsonl")
    return {"sequences": len(log), "loadings": sum(x["loadings"] for x in log),
            "wall_h": sum(x["wall_s"] for x in log) / 3600,
            "cpu_h": sum(x["cpu_s"] for x in log if "cpu_s" in x) / 3600,
            "sequences_without_cpu": sum("cpu_s" not in x for x in log)}


def _curves(out: Path, window: int = 50) -> Path | None:
    """Payload, energy per tonne and failures along each training run (rolling means), against loadings and
    against CPU-hours."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sys.path.insert(0, str(ROOT))
    from hrl.export import _rolling, read_scalars
    runs = [(lab, read_scalars(ROOT / d / "tb")) for lab, d in TRAINING if (ROOT / d / "tb").is_dir()]
    runs = [(lab, s) for lab, s in runs if "loading/mass_t" in s]
    if not runs:
        return None
    fig, ax = plt.subplots(2, 2, figsize=(11, 7))
    for i, (lab, s) in enumerate(runs):
        m, e = s["loading/mass_t"][1], s["loading/energy_MJ"][1]
        cpu = s["time/cpu_h"][1] if len(s.get("time/cpu_h", ((), ()))[1]) == len(m) else None
        k = np.arange(1, len(m) + 1)
        ax[0, 0].plot(k, _rolling(m, window), color=f"C{i}", label=lab)
        ax[0, 1].plot(k, _rolling(e, window) / np.maximum(_rolling(m, window), 1e-9), color=f"C{i}", label=lab)
        ax[1, 0].plot(k, 100 * _rolling(s["loading/failure"][1], window), color=f"C{i}", label=lab)
        if cpu is not None:
            ax[1, 1].plot(cpu, _rolling(m, window), color=f"C{i}", label=lab)
    for a, (xl, yl) in zip(ax.flat, (("training loading", "payload [t]"), ("training loading", "energy per tonne [MJ/t]"),
                                     ("training loading", "failures [%]"), ("CPU-hours of the run", "payload [t]"))):
        a.set_xlabel(xl); a.set_ylabel(yl); a.grid(alpha=0.3)
    ax[0, 0].legend(fontsize=8)
    fig.suptitle(f"Training runs (rolling means of {window} loadings; piles dug up to the curriculum's generation)")
    fig.tight_layout()
    path = out / "training_curves.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _settle_fix_check() -> list[str]:
    """The tuned ALC's loadings run before the settle fix (docs/soil_mpm.md, Piles) against the same loadings of
    its protocol after it, paired by loading index: what the fix changed in the figures."""
    old_f, new_f = SAVED / "alc_tuned_random_before_settle_fix.jsonl", RUNS / "table" / "alc_tuned_random" / "loadings.jsonl"
    if not (old_f.exists() and new_f.exists()):
        return []
    old, new = ({r["index"]: r for r in _jsonl(f)} for f in (old_f, new_f))
    common = sorted(set(old) & set(new))
    if len(common) < 2:
        return []
    lines = ["## The settle fix, checked on the tuned ALC (the same loadings before and after it, paired)", "",
             "| figure | before | after | after − before (SE) |", "|---|---|---|---|"]
    for key, scale, label in (("mass", 1e-3, "mass [t]"), ("energy", 1e-6, "energy [MJ]"), ("duration", 1.0, "duration [s]")):
        a = np.array([old[i][key] for i in common]) * scale
        b = np.array([new[i][key] for i in common]) * scale
        d = b - a
        lines.append(f"| {label} | {a.mean():.3f} | {b.mean():.3f} | {d.mean():+.3f} ({d.std(ddof=1) / np.sqrt(d.size):.3f}) |")
    same = sum(old[i]["mass"] == new[i]["mass"] for i in common)
    return lines + ["", f"{len(common)} loadings in common; {same} of them loaded the same mass to the bit.", ""]


def report(out: Path) -> Path:
    """docs/results_13 from what exists: the table of the finished protocols (lhd compare; unfinished ones are
    named, not tabled), the training curves, and what everything cost. Run again when more has finished."""
    out.mkdir(parents=True, exist_ok=True)
    done, partial = [], []
    for name, d in TABLE:
        f = RUNS / "table" / d / "loadings.jsonl"
        n = sum(1 for x in f.open() if x.strip()) if f.exists() else 0
        (done if n >= 953 else partial).append((name, d, n))
    if done:
        args = ["compare", *[f"{n}=runs/table/{d}" for n, d, _ in done], "--out", str(out.relative_to(ROOT))]
        if any(n == "ALC" for n, _, _ in done):
            args += ["--baseline", "ALC"]
        subprocess.run(LHD + args, cwd=ROOT, check=True, env={**os.environ, **ENV}, stdout=subprocess.DEVNULL)
    curves = _curves(out)
    chosen = _chosen()
    md = ["# Issue 13: the reproduction's table, its training and its cost", "",
          "Written by `scripts/issue13.py --report` from runs/ (the table itself: `table.md`, by `lhd compare`).", "",
          "## Protocols", "", "| row | directory | loadings | wall h | CPU h |", "|---|---|---|---|---|"]
    costs = {"protocols": {}, "validation": {}, "training": {}}
    for name, d, n in done + partial:
        c = _eval_cost(RUNS / "table" / d)
        costs["protocols"][name] = {"dir": f"runs/table/{d}", "loadings": n, **c}
        cpu = f"{c['cpu_h']:.2f}" + (f" (+{c['sequences_without_cpu']} sequences unmeasured)"
                                     if c["sequences_without_cpu"] else "")
        md.append(f"| {name} | runs/table/{d} | {n} of 953{'' if n >= 953 else ' (not tabled)'} | "
                  f"{c['wall_h']:.2f} | {cpu} |")
    md += ["", "## Snapshot choices (40 validation loadings each, seed 777; highest mean mass)", "",
           "| controller | chosen | candidates: loading mass [t] (t/s) |", "|---|---|---|"]
    for name, rec in chosen.items():
        cands = "; ".join(f"L{k} {v['mass_t']:.2f} ({v['t_per_s']:.3f})" for k, v in rec["candidates"].items())
        md.append(f"| {name} | L{rec['loading']} | {cands} |")
        for k, v in rec["candidates"].items():
            costs["validation"][f"{name}_L{k}"] = _eval_cost(ROOT / v["dir"])
    md += ["", "## Training", "", "| run | loadings | CPU h (learner + Ray workers) | wall h | processes |",
           "|---|---|---|---|---|"]
    for lab, d in TRAINING:
        f = ROOT / d / "summary.json"
        if f.exists():
            st = json.loads(f.read_text())
            costs["training"][lab] = {k: st.get(k) for k in ("loadings", "cpu_hours", "wall_s", "sessions")}
            md.append(f"| {lab} | {st.get('loadings', 0)} | {st.get('cpu_hours', 0):.2f} | "
                      f"{st.get('wall_s', 0) / 3600:.2f} | {st.get('sessions', 0)} |")
    def total(group):
        cs = costs[group].values()
        return (sum(c["wall_h"] for c in cs), sum(c["cpu_h"] for c in cs), sum(c["sequences_without_cpu"] for c in cs))
    (vw, vc, vn), (pw, pc, pn) = total("validation"), total("protocols")
    md += ["", f"Evaluation cost so far: validation {vw:.2f} h of wall time, {vc:.2f} CPU-h measured ({vn} sequences "
           f"logged before CPU time was recorded); protocols {pw:.2f} h of wall time, {pc:.2f} CPU-h measured ({pn} "
           "sequences without). Each sequence runs on one core (A's choice and protocol: two sequences at a time on two Ray workers); CPU-h are the sequences' own.", ""]
    md += _settle_fix_check()
    if curves:
        md += ["![training curves](training_curves.png)", ""]
    lost = [lab for lab, d in TRAINING if not (ROOT / d / "tb").is_dir() and (ROOT / d / "summary.json").exists()]
    if lost:
        md += [f"No TensorBoard log here for {', '.join(lost)}: the run was unpacked from its exported state on a "
               "fresh machine (the log stayed on the machine that trained it; `models/<X>/curve.png` is its curve, "
               "and `training_curves_first_machine.png` the figure drawn there on 18 Dec, with A's first, lost run "
               "at 385 loadings).", ""]
    (out / "costs.json").write_text(json.dumps(costs, indent=1) + "\n")
    (out / "README.md").write_text("\n".join(md))
    return out / "README.md"


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plan", action="store_true", help="print where the runs stand and start nothing")
    p.add_argument("--lanes", default="1,2", help="which lanes to run (default both: one per core)")
    p.add_argument("--report", nargs="?", const="docs/results_13", metavar="DIR",
                   help="write the report from what exists (default docs/results_13) and start nothing")
    p.add_argument("--save", action="store_true", help="copy the evaluations' records to docs/data/table13 (to commit "
                   "at a stop; a start on a fresh machine copies them back) and start nothing")
    a = p.parse_args(argv)
    if a.plan:
        plan()
        return 0
    if a.report:
        print(report(ROOT / a.report))
        return 0
    if a.save:
        for d in save():
            print(d.relative_to(ROOT))
        return 0
    restore()
    log(f"steps run in {ensure_world()} (the world of commit {WORLD_COMMIT[:10]})")

    def stop(*_):
        with _lock:
            for c in _children:
                c.terminate()
        sys.exit(1)

    signal.signal(signal.SIGTERM, stop)
    errors = []

    def guarded(fn):
        try:
            fn()
        except Exception as e:  # one lane's failure does not stop the other
            errors.append(f"{fn.__name__}: {e}")
            log(f"{fn.__name__} stopped: {e}")

    lanes = [threading.Thread(target=guarded, args=(fn,), name=fn.__name__)
             for k, fn in (("1", lane1), ("2", lane2)) if k in a.lanes.split(",")]
    for t in lanes:
        t.start()
    for t in lanes:
        t.join()
    if not errors:
        log(f"all done; report: {report(ROOT / 'docs' / 'results_13')}")
    else:
        log("stopped: " + "; ".join(errors))
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
