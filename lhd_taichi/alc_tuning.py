"""`lhd tune-alc`: tune the admittance controller (ALC) in simulation with CMA-ES.

CMA-ES (Hansen's maintained `cma` package, `cma.CMAEvolutionStrategy`) over the knobs of SPACE,
each mapped onto [0, 1] (logarithmically where SPACE says so) and kept in bounds by `cma`'s
bound handling. Per generation g:

* every candidate runs the same loadings: `--piles` initial piles (shapes in order) x `--loadings`
  consecutive loadings each, with piles and seeds that depend on g only (shared by the candidates,
  so they are compared on the same piles; new ones every generation, so no candidate is tuned to
  one pile);
* the incumbent (the best parameters so far) is re-evaluated on the same loadings: a lucky
  candidate must beat it on equal terms, and the incumbent's score is the mean over all its
  evaluations (its first, noisy, score does not stick);
* a candidate's score (to be maximised; CMA minimises its negative) is

      score = mean over loadings of (mass [t] of a completed loading, 0 for a failed one)
              - failure_penalty * failure rate  [- energy_weight * mean energy MJ]

  with `--objective productivity` the per-loading mass is divided by its duration (t/s);
* the candidates (and the incumbent) are evaluated in parallel by `--workers` worker processes
  (default: the machine's cores), or by Ray workers with `--ray [ADDRESS]` (hrl/distributed.py,
  docs/ray.md), each one Taichi thread (`LHD_TI_THREADS=1`) with its own world built once;
* each finished evaluation is appended to `--state`.jobs.jsonl (fsynced) and the generation's
  candidates are saved with the state before any is evaluated: a run killed mid-generation and
  resumed evaluates only the candidates that had not finished;
* after each generation the whole state (the pickled CMA object, the incumbent, the history, the
  arguments) is written atomically to `--state`; `--resume` continues from it (the arguments of
  the first run are kept, `--generations` may be raised).

Writes `--out` (default runs/tune_alc/alc_tuned.yaml; configs/alc_tuned.yaml only when asked)
with a header naming the command, the incumbent's score, its number of evaluations and metrics,
and `--log` (JSON lines, one per evaluated candidate). The tuned config is then compared with the
untuned one on evaluation seeds it never saw with `lhd eval` / `lhd bench alc --seed ...`.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pickle
import sys
import time
from dataclasses import asdict

import numpy as np

#: searched parameters: (name, low, high, log-scaled)
SPACE = (
    ("f_ref", 5.0e4, 3.0e5, True),
    ("b", 1.0e5, 6.0e5, True),
    ("k_exit", 0.02, 0.2, True),
    ("k_curl", 0.2, 1.5, True),
    ("curl_bias", 0.05, 0.4, False),
    ("dig_throttle", 0.4, 1.0, False),
    ("exit_lift", 0.35, 0.8, False),
    ("approach_lift", 0.005, 0.1, False),
    ("slip_throttle_factor", 0.1, 0.6, False),
    ("dig_time_max", 6.0, 20.0, False),
)


def to_unit(params: dict) -> list[float]:
    """ALC parameters -> the search vector in [0, 1]^d."""
    out = []
    for name, lo, hi, log in SPACE:
        v = float(np.clip(params[name], lo, hi))
        out.append((math.log(v / lo) / math.log(hi / lo)) if log else (v - lo) / (hi - lo))
    return out


def from_unit(x, base: dict) -> dict:
    """The search vector (clipped to [0, 1]) -> a full ALC parameter dict on top of `base`."""
    out = dict(base)
    for (name, lo, hi, log), u in zip(SPACE, x):
        u = float(np.clip(u, 0.0, 1.0))
        out[name] = float(lo * (hi / lo) ** u) if log else float(lo + u * (hi - lo))
    return out


def score(recs: list[dict], objective: str = "mass", failure_penalty: float = 5.0, energy_weight: float = 0.0) -> float:
    """Larger is better. A failed loading counts 0 t (or 0 t/s) and adds failure_penalty / n."""
    if not recs:
        return -math.inf
    vals = []
    for r in recs:
        m = 0.0 if r["failure"] else r["mass"] / 1e3
        vals.append(m / max(r["duration"], 1e-6) if objective == "productivity" else m)
    fail = float(np.mean([bool(r["failure"]) for r in recs]))
    energy = float(np.mean([r["energy"] for r in recs])) / 1e6
    return float(np.mean(vals)) - failure_penalty * fail - energy_weight * energy


def generation_plan(gen: int, seed: int, piles: int, loadings: int) -> list[tuple[str, int]]:
    """The (pile shape, pile seed) sequences of generation `gen`: the same for every candidate."""
    from .config import PILE_SHAPES
    return [(PILE_SHAPES[(gen + i) % 4], seed + 100_003 * gen + 1_009 * i) for i in range(piles)]


# ---- the worker side -------------------------------------------------------------------------------------
_WORKER: dict = {}


def _worker_init(env_config: str, env_overrides: dict) -> None:
    os.environ["LHD_TI_THREADS"] = "1"  # one Taichi thread per worker: the workers share the cores
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    from .alc import measurements_only
    from .config import load_env_config
    _WORKER["cfg"] = measurements_only(load_env_config(env_config, env_overrides))  # the ALC renders nothing
    _WORKER["env"] = None


def run_loadings(cfg, params: dict, plan, loadings: int, env=None) -> list[dict]:
    """The ALC with `params` over the plan's piles, `loadings` consecutive loadings each; one record per loading.
    A loading that hit a soil error is a failure; its sequence continues on a fresh pile of the same shape."""
    from lhd_common.config import load_config

    from .alc import ALC, ALCConfig
    from .envs import MuckingEnv
    if env is None:
        env = MuckingEnv(cfg, seed=0)
    alc = ALC(load_config(ALCConfig, params), position_mode="edge", target_range=cfg.target_y_range).bind(env)
    recs = []
    for shape, pseed in plan:
        env.unwrapped.reset_pile(pile_shape=shape, seed=pseed)
        for k in range(loadings):
            y = float(alc.choose_position(env=env)[0]) * cfg.target_y_range
            obs, _ = env.reset(seed=pseed + 17 * (k + 1), options={"target_y": y})
            alc.reset(y)
            while True:
                obs, _r, te, tr, info = env.step(alc.act(obs))
                if te or tr:
                    break
            rec = {key: info[key] for key in ("mass", "duration", "energy", "failure")}
            rec.update(pile_shape=shape, pile_seed=pseed, loading=k, target_y=y, soil_error="soil_error" in info)
            recs.append(rec)
            if rec["soil_error"]:
                env.unwrapped.reset_pile(pile_shape=shape, seed=pseed + 7919 * (k + 1))
    return recs


def _worker_env():
    """This worker's environment, built on first use and kept (one world, compiled once per worker)."""
    if _WORKER.get("env") is None:
        from .envs import MuckingEnv
        _WORKER["env"] = MuckingEnv(_WORKER["cfg"], seed=0)
    return _WORKER["env"]


def _evaluate(job: tuple) -> tuple:
    key, params, plan, loadings = job
    t0 = time.perf_counter()
    try:
        recs = run_loadings(_WORKER["cfg"], params, plan, loadings, env=_worker_env())
    except Exception as e:  # a crashed candidate is scored as all failures, the run goes on
        recs = [{"mass": 0.0, "duration": 48.0, "energy": 0.0, "failure": True, "error": repr(e)[:300]}]
        _WORKER["env"] = None
    return key, recs, time.perf_counter() - t0


# ---- the driver ------------------------------------------------------------------------------------------
def _save_state(path: str, state: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump(state, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _append_job(path: str, gen: int, key, recs: list[dict], dt: float) -> None:
    """One finished evaluation of the current generation (fsynced): a killed run keeps it."""
    with open(path, "a") as f:
        f.write(json.dumps({"gen": gen, "key": key, "recs": recs, "wall_s": dt},
                           default=lambda o: o.item() if hasattr(o, "item") else str(o)) + "\n")  # numpy scalars
        f.flush()
        os.fsync(f.fileno())


def _done_jobs(path: str, gen: int, jobs: list) -> dict:
    """The evaluations of generation `gen` already in `path` (a torn last line is skipped)."""
    keys, out = {j[0] for j in jobs}, {}
    if os.path.exists(path):
        with open(path) as f:
            for line in f:
                try:
                    d = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if d.get("gen") == gen and d.get("key") in keys:
                    out[d["key"]] = (d["recs"], d["wall_s"])
    return out


def _summary(recs: list[dict]) -> dict:
    m = np.array([r["mass"] for r in recs]) / 1e3
    d = np.array([r["duration"] for r in recs])
    f = np.array([bool(r["failure"]) for r in recs])
    return {"loadings": len(recs), "mass_t": round(float(m.mean()), 3), "mass_std_t": round(float(m.std()), 3),
            "productivity_t_per_s": round(float(np.mean(m / np.maximum(d, 1e-6))), 3),
            "energy_MJ": round(float(np.mean([r["energy"] for r in recs])) / 1e6, 3),
            "failure_rate": round(float(f.mean()), 3), "errors": sum(1 for r in recs if "error" in r)}


def parse_args(argv):
    p = argparse.ArgumentParser(prog="lhd tune-alc", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="env", help="env config (default configs/env.yaml)")
    p.add_argument("--base", default="alc", help="ALC config the search starts from (the initial mean and incumbent)")
    p.add_argument("--generations", type=int, default=12)
    p.add_argument("--popsize", type=int, default=8, help="CMA-ES population (>= 8)")
    p.add_argument("--sigma0", type=float, default=0.2, help="initial CMA step size in the unit box")
    p.add_argument("--piles", type=int, default=2, help="initial piles per candidate and generation")
    p.add_argument("--loadings", type=int, default=2, help="consecutive loadings per pile")
    p.add_argument("--objective", default="mass", choices=["mass", "productivity"])
    p.add_argument("--failure-penalty", type=float, default=5.0,
                   help="score units (t, or t/s) per unit failure rate, on top of the failed loading's 0")
    p.add_argument("--energy-weight", type=float, default=0.0, help="score units per MJ")
    p.add_argument("--workers", type=int, default=0, help="worker processes (0: the machine's cores)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--state", default="runs/tune_alc/state.pkl", help="checkpoint file (written every generation)")
    p.add_argument("--log", default="", help="JSON lines of every evaluation (default: next to --state)")
    p.add_argument("--out", default="runs/tune_alc/alc_tuned.yaml")
    p.add_argument("--resume", action="store_true", help="continue from --state")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="env config overrides")
    from hrl.distributed import add_ray_arguments
    add_ray_arguments(p)
    a = p.parse_args(argv)
    if a.popsize < 8:
        p.error("--popsize must be >= 8")
    return a


def main(argv: list[str]) -> int:
    a = parse_args(argv)
    import multiprocessing as mp

    import cma

    from lhd_common.config import parse_overrides

    from .alc import load_alc_config

    argv_str = " ".join(argv)
    if a.resume:
        if not os.path.isfile(a.state):
            raise SystemExit(f"--resume: no state file {a.state}")
        with open(a.state, "rb") as f:
            st = pickle.load(f)
        gens, ray_now = a.generations, {"ray": a.ray, "ray_workers": a.ray_workers}
        if a.workers:
            ray_now["workers"] = a.workers
        # the plan is the first run's; the executor (--ray; --workers when given) is this command's
        a = argparse.Namespace(**{**vars(st["args"]), "generations": max(gens, st["args"].generations),
                                  "resume": True, **ray_now})
        print(f"tune-alc: resuming at generation {st['gen']} of {a.generations}", file=sys.stderr, flush=True)
    else:
        if os.path.exists(a.state):
            raise SystemExit(f"{a.state} exists: pass --resume to continue it, or another --state")
        base = asdict(load_alc_config(a.base))
        es = cma.CMAEvolutionStrategy(to_unit(base), a.sigma0,
                                      {"popsize": a.popsize, "bounds": [0.0, 1.0], "seed": a.seed + 1, "verbose": -9})
        st = {"args": a, "argv": argv_str, "base": base, "es": es, "gen": 0, "history": [],
              "incumbent": {"params": base, "scores": [], "recs": [], "from_gen": -1}, "wall_s": 0.0}
    log_path = a.log or os.path.join(os.path.dirname(os.path.abspath(a.state)), "evaluations.jsonl")
    ov = parse_overrides(a.set)
    ov.setdefault("pile", {})["loadings_per_pile"] = 1_000_000  # the plan replaces the piles itself
    from hrl.distributed import RayUnavailable, ray_options
    try:
        ray_opts = ray_options(a)
    except RayUnavailable as e:
        raise SystemExit(f"tune-alc: {e}") from None
    pool = None
    if ray_opts is not None:
        from hrl.distributed import RayJobs
        try:
            pool = RayJobs(a.config, ov, **ray_opts)
        except RayUnavailable as e:
            raise SystemExit(f"tune-alc: {e}") from None
    else:
        workers = a.workers or (os.cpu_count() or 1)
        if workers > 1:
            pool = mp.get_context("spawn").Pool(workers, initializer=_worker_init, initargs=(a.config, ov))
        else:
            _worker_init(a.config, ov)
    jobs_path = a.state + ".jobs.jsonl"
    es, inc = st["es"], st["incumbent"]
    try:
        while st["gen"] < a.generations and not es.stop().get("maxiter"):
            g, t0 = st["gen"], time.perf_counter()
            plan = generation_plan(g, a.seed, a.piles, a.loadings)
            if (st.get("pending") or {}).get("gen") == g:  # a run killed in this generation: the same candidates
                X = st["pending"]["X"]
            else:  # asked and saved before any is evaluated, so that a restart evaluates these, not new ones
                X = es.ask()
                st["pending"] = {"gen": g, "X": X}
                _save_state(a.state, st)
            jobs = [(i, from_unit(x, st["base"]), plan, a.loadings) for i, x in enumerate(X)]
            jobs.append(("incumbent", inc["params"], plan, a.loadings))
            results = _done_jobs(jobs_path, g, jobs)  # evaluations finished before a kill are not redone
            todo = [j for j in jobs if j[0] not in results]
            if len(todo) < len(jobs):
                print(f"tune-alc: generation {g}: {len(jobs) - len(todo)} of {len(jobs)} evaluations kept from the "
                      f"killed run", file=sys.stderr, flush=True)
            run = pool.imap_unordered(_evaluate, todo) if pool else map(_evaluate, todo)
            for k, r, dt in run:
                _append_job(jobs_path, g, k, r, dt)
                results[k] = (r, dt)
            errs = [r[0][0]["error"] for r in results.values() if r[0] and "error" in r[0][0]]
            if len(errs) == len(jobs):  # every evaluation crashed (a broken checkout, not the candidates)
                raise SystemExit(f"tune-alc: every evaluation of generation {g} crashed ({errs[0]}); "
                                 f"state kept at generation {g}, fix and --resume")
            scores = [score(results[i][0], a.objective, a.failure_penalty, a.energy_weight) for i in range(len(X))]
            es.tell(X, [-s for s in scores])
            inc_recs = results["incumbent"][0]
            inc_score = score(inc_recs, a.objective, a.failure_penalty, a.energy_weight)
            inc["scores"].append(inc_score)
            inc["recs"].extend(inc_recs)
            best = int(np.argmax(scores))
            replaced = scores[best] > inc_score  # on this generation's shared piles and seeds
            with open(log_path, "a") as f:
                for i, x in enumerate(X):
                    f.write(json.dumps({"gen": g, "candidate": i, "score": round(scores[i], 4),
                                        "params": jobs[i][1], **_summary(results[i][0])}) + "\n")
                f.write(json.dumps({"gen": g, "candidate": "incumbent", "score": round(inc_score, 4),
                                    "params": inc["params"], **_summary(inc_recs)}) + "\n")
            if replaced:
                inc = st["incumbent"] = {"params": jobs[best][1], "scores": [scores[best]],
                                         "recs": list(results[best][0]), "from_gen": g}
            dt = time.perf_counter() - t0
            st["wall_s"] += dt
            st["history"].append({"gen": g, "best": round(scores[best], 4), "median": round(float(np.median(scores)), 4),
                                  "incumbent_on_gen": round(inc_score, 4), "replaced": bool(replaced),
                                  "sigma": float(es.sigma), "wall_s": round(dt, 1)})
            st["gen"], st["pending"] = g + 1, None
            _save_state(a.state, st)
            if os.path.exists(jobs_path):
                os.unlink(jobs_path)
            print(json.dumps(st["history"][-1]), file=sys.stderr, flush=True)
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()  # (RayJobs: the workers are killed)
    write_config(a, st)
    out = {"tune": "alc", "out": a.out, "generations": st["gen"], "incumbent_score": round(float(np.mean(inc["scores"])), 4),
           "incumbent_evaluations": len(inc["scores"]), **_summary(inc["recs"])}
    print(json.dumps(out), flush=True)
    return 0


def write_config(a, st: dict) -> None:
    import yaml
    inc = st["incumbent"]
    header = [
        "# Admittance controller tuned in simulation by `lhd tune-alc` (lhd_taichi/alc_tuning.py, CMA-ES from `cma`).",
        f"# command: lhd tune-alc {st['argv']}".rstrip(),
        f"# generations {st['gen']}, population {a.popsize}, {a.piles} piles x {a.loadings} loadings per candidate, "
        f"seed {a.seed}, objective {a.objective}, failure penalty {a.failure_penalty}",
        f"# incumbent: from generation {inc['from_gen']} (-1: the base config), score {np.mean(inc['scores']):.4f} "
        f"(mean of {len(inc['scores'])} evaluations on shared piles)",
        f"# its loadings in tuning: {json.dumps(_summary(inc['recs'])) if inc['recs'] else '-'}",
        f"# wall time {st['wall_s']:.0f} s. Training seeds only: compare on unseen evaluation seeds before use.",
    ]
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out, "w") as f:
        f.write("\n".join(header) + "\n")
        yaml.safe_dump({k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in inc["params"].items()},
                       f, sort_keys=False)
