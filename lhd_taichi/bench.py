"""`lhd bench env` and `lhd bench alc`: one JSON line each on stdout (progress on stderr).

bench env: control steps per second and the realtime factor (simulated s per wall-clock s)
of one MuckingEnv and of N batched ones (MuckingVectorEnv, one soil solver), with the MA's full
observation (depth image, lidar, stacked scalars) rendered every step, at the env config's soil preset
(`train_fast` since 18 Dec; `--set preset=train` for the 8-particle lattice).
The loader drives into the pile under the ALC so that the soil near the bucket is awake (an
idle world would flatter the figure). Piles are built (settled) and cached before timing.
Unless `--no-host-probe`, each mode's `host_before` and the top-level `host_end` give what the cores delivered just
before that mode and after the last (lhd_common/host.py): the machines swing between spells within a minute, and a
vector mode's aggregate cannot pass what every core together gives (`loop_ms_all`).

bench alc: the ALC over `--piles` initial piles x `--loadings` consecutive loadings each
(default 4 x 10 = 40): mean and std of mass [t], productivity [t/s], energy [MJ], position
error [m], and the failure rate.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def _cpu_info() -> dict:
    return {"cpus": os.cpu_count(), "load_avg_1m_start": round(os.getloadavg()[0], 2)}


def _run_env(env_or_venv, warmup: int, steps: int, batched: bool, seed: int, prof=None) -> tuple[float, int]:
    """Reset, drive `warmup` untimed control steps under the ALC (to the pile), then time `steps`
    more (the dig), resetting any loading that ends. Returns (wall seconds, env steps timed).
    With a `PhaseProfiler` it is reset and enabled for the timed steps (the ALC's own time goes
    to the phase "policy")."""
    from .alc import ALC
    from .profiling import NULL_PROFILER
    prof = prof or NULL_PROFILER
    envs = env_or_venv.envs if batched else [env_or_venv]
    if batched:
        env_or_venv.reset(seed=seed, options={"target_y": 0.0})
    else:
        env_or_venv.reset(seed=seed, options={"target_y": 0.0})
    alcs = [ALC().bind(e) for e in envs]
    for a, e in zip(alcs, envs):
        a.reset(e.target_y)
    t0 = None
    for k in range(warmup + steps):
        if k == warmup:
            prof.reset()
            prof.enabled = prof is not NULL_PROFILER
            t0 = time.perf_counter()
        if batched:
            with prof("policy"):
                act = np.stack([a.act(None) for a in alcs])
            env_or_venv.step(act)  # SAME_STEP autoreset inside
        else:
            with prof("policy"):
                act = alcs[0].act(None)
            obs, r, te, tr, info = env_or_venv.step(act)
            if te or tr:
                with prof("reset"):
                    env_or_venv.reset()
                alcs[0].reset(env_or_venv.target_y)
    wall = time.perf_counter() - t0
    prof.enabled = False
    return wall, steps * len(envs)


def _worker_step_split(times: np.ndarray, step_ms: float, policy_ms: float) -> dict:
    """Where a process vector step's wall time goes, from each worker's own time in each step (s, (workers,
    steps)): the mean worker's step, the wait for the slowest worker beyond it (a lockstep vector env idles its
    faster workers), and the rest (the IPC, this process's part of the step; the policy is timed apart)."""
    if times.ndim != 2 or times.size == 0:
        return {}
    mean, slowest = 1e3 * float(times.mean()), 1e3 * float(times.max(axis=0).mean())
    return {"mean": round(mean, 3), "slowest": round(slowest, 3), "wait_for_slowest": round(slowest - mean, 3),
            "ipc_and_parent": round(step_ms - policy_ms - slowest, 3)}


def _run_process_env(venv, warmup: int, steps: int, seed: int) -> tuple[float, int, dict, float, np.ndarray]:
    """`_run_env` for a ProcessVectorEnv: the ALCs run here on the workers' measurements (fetched
    with `call`, timed as "policy"); the workers profile their own phases. Returns (wall s, env
    steps timed, the workers' summed phase seconds, policy s, each worker's time in each timed step (workers, steps) s)."""
    from .alc import ALC
    venv.reset(seed=seed, options={"target_y": 0.0})
    alcs = [ALC() for _ in range(venv.num_envs)]
    for a in alcs:
        a.reset(0.0)
    t0, pol = None, 0.0
    for k in range(warmup + steps):
        if k == warmup:
            venv.call("profile", True)
            t0 = time.perf_counter()
        tp = time.perf_counter()
        ms = venv.call("measurements")
        act = np.stack([a.act(m) for a, m in zip(alcs, ms)])
        if k >= warmup:
            pol += time.perf_counter() - tp
        venv.step(act)  # SAME_STEP autoreset in the workers
    wall = time.perf_counter() - t0
    venv.call("profile", False, False)
    tot: dict = {}
    for snap in venv.call("profile_snapshot"):
        for key, v in snap.items():
            tot[key] = tot.get(key, 0.0) + v
    times = np.array(venv.call("step_times"), float)  # (workers, steps): each worker's time in each vector step
    return wall, steps * venv.num_envs, tot, pol, times


def _median_run(runs: list) -> tuple:
    """The (wall, record) of the median wall time of `runs` (the lower median for an even count)."""
    return sorted(runs, key=lambda r: r[0])[(len(runs) - 1) // 2]


def _phases(prof, steps: int, wall: float) -> dict:
    """ms per control step of the timed loop, by phase (see lhd_taichi.profiling)."""
    return prof.ms_per_step(prof.snapshot(), steps, wall)


def main_env(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd bench env", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="env")
    p.add_argument("--num-envs", type=int, default=4, help="batched environments (default 4)")
    p.add_argument("--process-envs", type=int, default=0,
                   help="environments of the process vector env, one worker process each (default: the CPU count)")
    p.add_argument("--modes", default="single,batched,process",
                   help="comma-separated: single, batched (one world, N envs), process (one process per env)")
    p.add_argument("--steps", type=int, default=96, help="timed control steps (default 96 = 6 s, the dig)")
    p.add_argument("--warmup", type=int, default=64, help="untimed steps first (the approach to the pile)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--repeat", type=int, default=1,
                   help="time each mode's dig N times from the same start (the same work): its figures are then the "
                        "median run's and `*_runs` lists every run (default 1)")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="EnvConfig overrides (dotted keys)")
    p.add_argument("--no-host-probe", action="store_true",
                   help="skip the host probe (lhd_common/host.py: what the cores deliver, before each mode and after)")
    a = p.parse_args(argv)
    if a.repeat < 1:
        p.error(f"--repeat must be >= 1, got {a.repeat}")
    if a.steps < 1:
        p.error(f"--steps must be >= 1, got {a.steps}")
    if a.warmup < 0:
        p.error(f"--warmup must be >= 0, got {a.warmup}")
    if a.process_envs < 0:
        p.error(f"--process-envs must be >= 1 (or 0: the CPU count), got {a.process_envs}")
    modes = [m.strip() for m in a.modes.split(",") if m.strip()]
    unknown = [m for m in modes if m not in ("single", "batched", "process")]
    if unknown or not modes:
        p.error(f"--modes: unknown mode(s) {unknown} (have single, batched, process)" if unknown else "--modes is empty")
    if "batched" in modes and a.num_envs < 2:
        p.error(f"--num-envs must be >= 2 for the batched mode, got {a.num_envs}")
    from .config import load_env_config
    from .envs import MuckingEnv
    from .vector import MuckingVectorEnv
    cfg = load_env_config(a.config, _overrides(a.set))
    out = {"bench": "env", "preset": cfg.preset, "control_dt": cfg.control_dt,
           "depth": [cfg.ma_camera.height, cfg.ma_camera.width], **_cpu_info()}
    from lhd_common.host import probe

    def host_before() -> dict:
        """The host probe's reading for the mode about to be timed ({} with --no-host-probe)."""
        if a.no_host_probe:
            return {}
        h = probe()
        _log("host:", h)
        return {"host_before": h}
    from .profiling import PhaseProfiler
    if "single" in modes:
        _log("building one environment (the first run settles and caches the piles) ...")
        env = MuckingEnv(cfg, seed=a.seed)
        hb = host_before()
        runs = []
        for _ in range(a.repeat):  # each from the same pile and seed: the same dig
            env.reset_pile(pile_shape="convex", seed=a.seed)
            wall, n = _run_env(env, a.warmup, a.steps, False, a.seed, prof=env.world.prof)
            runs.append((wall, _phases(env.world.prof, a.steps, wall)))
        wall, phases = _median_run(runs)
        out["single"] = {"steps_per_s": round(n / wall, 3), "realtime_factor": round(n * cfg.control_dt / wall, 3),
                         "particles": int(env.world.soil.particle_count(0)),
                         "substeps_per_control": env.world.last_substeps,
                         "phases_ms": phases}
        out["single"].update(hb)
        if a.repeat > 1:
            out["single"]["realtime_factor_runs"] = [round(n * cfg.control_dt / w, 3) for w, _ in runs]
        from soil_mpm import runtime
        rt = runtime.settings() or {}
        out["single"]["taichi_threads"] = rt.get("threads")
        out["single"]["pinned_workers"] = rt.get("pinned_workers", 0)  # soil_mpm/affinity.py
        _log("single:", out["single"])
        env.close()
    if "batched" in modes:
        venv = MuckingVectorEnv(a.num_envs, cfg, seed=a.seed)
        hb = host_before()
        runs = []
        for _ in range(a.repeat):
            for e in venv.envs:
                e.reset_pile(pile_shape="convex", seed=a.seed)
            wall, n = _run_env(venv, a.warmup, a.steps, True, a.seed, prof=venv.world.prof)
            runs.append((wall, _phases(venv.world.prof, a.steps, wall)))
        wall, phases = _median_run(runs)
        out["batched"] = {"num_envs": a.num_envs, "steps_per_s": round(n / wall, 3),
                          "realtime_factor_aggregate": round(n * cfg.control_dt / wall, 3),
                          "realtime_factor_per_env": round(n * cfg.control_dt / wall / a.num_envs, 3),
                          # per vector step (all num_envs envs advance together)
                          "phases_ms": phases}
        out["batched"].update(hb)
        if a.repeat > 1:
            out["batched"]["realtime_factor_aggregate_runs"] = [round(n * cfg.control_dt / w, 3) for w, _ in runs]
        _log("batched:", out["batched"])
        venv.close()
    if "process" in modes:
        from .async_vector import ProcessVectorEnv
        npe = a.process_envs or (os.cpu_count() or 1)
        _log(f"starting {npe} worker processes ...")
        venv = ProcessVectorEnv(npe, cfg, seed=a.seed)
        hb = host_before()
        runs = []
        for _ in range(a.repeat):
            venv.call("reset_pile", pile_shape="convex", seed=a.seed)
            wall, n, tot, pol, times = _run_process_env(venv, a.warmup, a.steps, a.seed)
            # the workers' phases: ms per control step of one env (mean over the workers); "rest" here is
            # the vector step's wall time not spent in the mean worker's phases (IPC, waiting for the
            # slowest worker, the ALCs in this process)
            ph = PhaseProfiler.ms_per_step(tot, n)
            ph["policy"] = round(1e3 * pol / a.steps, 3)
            step_ms = 1e3 * wall / a.steps
            ph["rest"] = round(step_ms - sum(v for k, v in ph.items()), 3)
            ph["total"] = round(step_ms, 3)
            runs.append((wall, (ph, _worker_step_split(times, step_ms, ph["policy"]))))
        wall, (ph, split) = _median_run(runs)
        out["process"] = {"num_envs": npe, "steps_per_s": round(n / wall, 3),
                          "realtime_factor_aggregate": round(n * cfg.control_dt / wall, 3),
                          "realtime_factor_per_env": round(n * cfg.control_dt / wall / npe, 3),
                          "taichi_threads_per_worker": 1, "phases_ms": ph,
                          "worker_step_ms": split}
        out["process"].update(hb)
        if a.repeat > 1:
            out["process"]["realtime_factor_aggregate_runs"] = [round(n * cfg.control_dt / w, 3) for w, _ in runs]
        _log("process:", out["process"])
        venv.close()
    vec = {k: out[k]["realtime_factor_aggregate"] for k in ("batched", "process") if k in out}
    if vec:
        out["best_vector"] = max(vec, key=vec.get)
    out["load_avg_1m_end"] = round(os.getloadavg()[0], 2)
    if not a.no_host_probe:
        out["host_end"] = probe()
    print(json.dumps(out), flush=True)
    return 0


def _overrides(pairs: list[str]) -> dict:
    """["a.b=1", "c=x"] -> nested dict with YAML-parsed values."""
    from lhd_common.config import ConfigError, parse_overrides
    try:
        return parse_overrides(pairs)
    except ConfigError as e:
        raise SystemExit(str(e)) from None


def run_alc_loadings(cfg, alc_cfg, piles=("convex", "concave", "left_skewed", "right_skewed"), loadings: int = 10,
                     seed: int = 0, position_mode: str = "edge", progress: bool = True, env=None,
                     record_file=None, pile_offset: int = 0) -> list[dict]:
    """The ALC over len(piles) x loadings consecutive loadings; one record per loading. Pile i (counted from
    `pile_offset`) depends on nothing before it (its pile, seeds and, with random positions, the ALC's draws
    are seeded by i), so piles run apart (`lhd bench alc --workers`) give the same records."""
    from .alc import ALC
    from .envs import MuckingEnv
    from tqdm import tqdm
    own = env is None
    if own:
        env = MuckingEnv(cfg, seed=seed)
    recs = []
    bar = tqdm(total=len(piles) * loadings, desc="ALC loadings", disable=not progress, file=sys.stderr)
    for pi, shape in enumerate(piles, start=pile_offset):
        alc = ALC(alc_cfg, position_mode=position_mode, target_range=cfg.target_y_range, seed=seed + 1000 * pi).bind(env)
        env.unwrapped.reset_pile(pile_shape=shape, seed=seed + 1000 * pi)
        for k in range(loadings):
            y = float(alc.choose_position(env=env)[0]) * cfg.target_y_range
            obs, _ = env.reset(seed=seed + 1000 * pi + k, options={"target_y": y})
            alc.reset(y)
            while True:
                obs, r, te, tr, info = env.step(alc.act(obs))
                if te or tr:
                    break
            rec = {k2: info[k2] for k2 in ("mass", "duration", "energy", "position_error", "failure", "fill_fraction",
                                            "flatness", "pile_shape", "loading_index")}
            rec["target_y"] = y
            rec["soil_error"] = str(info["soil_error"]) if info.get("soil_error") else False
            recs.append(rec)
            if record_file is not None:  # written as we go: a cut run keeps its loadings
                record_file.write(json.dumps(rec) + "\n")
                record_file.flush()
            bar.update(1)
            bar.set_postfix(mass_t=f"{rec['mass'] / 1e3:.1f}", dur_s=f"{rec['duration']:.1f}")
            if rec["soil_error"]:  # the env discarded its pile: continue this sequence on a fresh one
                env.unwrapped.reset_pile(pile_shape=shape, seed=seed + 1000 * pi + 100 + k)
    bar.close()
    if own:
        env.close()
    return recs


_WORKER_ENV = {}


def _alc_pile(job: tuple) -> list[dict]:
    """One pile's sequence in a worker process (its world is kept for the worker's next pile)."""
    cfg, alc_cfg, shape, pi, loadings, seed, position_mode = job
    from .envs import MuckingEnv
    if "env" not in _WORKER_ENV:
        _WORKER_ENV["env"] = MuckingEnv(cfg, seed=seed)
    return run_alc_loadings(cfg, alc_cfg, piles=[shape], loadings=loadings, seed=seed, position_mode=position_mode,
                            progress=False, env=_WORKER_ENV["env"], pile_offset=pi)


def run_alc_parallel(cfg, alc_cfg, piles, loadings: int, seed: int, position_mode: str, workers: int,
                     pile_offset: int = 0, record_file=None, progress: bool = True) -> list[dict]:
    """run_alc_loadings with the piles spread over `workers` spawned processes (one world and one Taichi thread
    each). Records come back in pile order, the same as one process gives (tests/env/test_bench_alc.py); each
    pile's records are written to `record_file` when it ends."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from tqdm import tqdm
    from .async_vector import worker_environment
    jobs = [(cfg, alc_cfg, shape, pi, loadings, seed, position_mode) for pi, shape in enumerate(piles, start=pile_offset)]
    done = {}
    bar = tqdm(total=len(jobs), desc="ALC piles", disable=not progress, file=sys.stderr)
    # the workers start with one Taichi and one BLAS thread each
    with worker_environment(), ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(_alc_pile, j): j[3] for j in jobs}
        for fut in as_completed(futs):
            recs = fut.result()
            done[futs[fut]] = recs
            if record_file is not None:
                record_file.write("".join(json.dumps(r) + "\n" for r in recs))
                record_file.flush()
            bar.update(1)
    bar.close()
    return [r for pi in sorted(done) for r in done[pi]]


def summarize(recs: list[dict]) -> dict:
    m = np.array([r["mass"] for r in recs]) / 1e3
    d = np.array([r["duration"] for r in recs])
    e = np.array([r["energy"] for r in recs]) / 1e6
    pe = np.array([r["position_error"] for r in recs])
    f = np.array([r["failure"] for r in recs], bool)
    prod = m / np.maximum(d, 1e-9)

    def ms(x):
        return [round(float(np.mean(x)), 3), round(float(np.std(x)), 3)] if len(x) else [None, None]
    return {"loadings": len(recs), "mass_t": ms(m), "productivity_t_per_s": ms(prod), "energy_MJ": ms(e),
            "position_error_m": ms(pe), "duration_s": ms(d), "failure_rate": round(float(f.mean()), 3) if len(f) else None,
            "mass_completed_t": ms(m[~f]), "soil_errors": int(sum(bool(r.get("soil_error")) for r in recs))}


def main_alc(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="lhd bench alc", description="ALC loading metrics (mass, productivity, energy, failures)")
    p.add_argument("--config", default="env_eval", help="env config (default env_eval: density 2900 kg/m^3)")
    p.add_argument("--alc", default="alc", help="ALC config (default configs/alc.yaml)")
    p.add_argument("--piles", type=int, default=4, help="initial piles (default 4: all shapes)")
    p.add_argument("--first-pile", type=int, default=0, help="index of the first initial pile (to split a run)")
    p.add_argument("--loadings", type=int, default=10, help="consecutive loadings per pile (default 10)")
    p.add_argument("--positions", default="edge", choices=["edge", "center", "random"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="", help="also write the per-loading records (JSON lines) here")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE")
    p.add_argument("--workers", type=int, default=0,
                   help="worker processes, one pile at a time each (default 0: one per core, at most one per pile; "
                        "1: this process)")
    a = p.parse_args(argv)
    if a.workers < 0:
        p.error(f"--workers must be >= 0, got {a.workers}")
    if a.piles < 1 or a.loadings < 1:
        p.error(f"--piles and --loadings must be >= 1, got {a.piles} and {a.loadings}")
    workers = a.workers or min(os.cpu_count() or 1, a.piles)
    from .alc import load_alc_config, measurements_only
    from .config import PILE_SHAPES, load_env_config
    cfg = load_env_config(a.config, {**_overrides(a.set), "pile": {**_overrides(a.set).get("pile", {}),
                                                                     "loadings_per_pile": max(a.loadings, 1)}})
    cfg = measurements_only(cfg)  # the ALC renders nothing
    t0 = time.perf_counter()
    f = open(a.out, "w") if a.out else None
    piles = [PILE_SHAPES[i % 4] for i in range(a.first_pile, a.first_pile + a.piles)]
    try:
        if workers > 1:
            recs = run_alc_parallel(cfg, load_alc_config(a.alc), piles, a.loadings, a.seed, a.positions, workers,
                                    pile_offset=a.first_pile, record_file=f)
        else:
            recs = run_alc_loadings(cfg, load_alc_config(a.alc), piles=piles, loadings=a.loadings, seed=a.seed,
                                    position_mode=a.positions, record_file=f, pile_offset=a.first_pile)
    finally:
        if f is not None:
            f.close()
    if f is not None and workers > 1:  # written as the piles ended: rewrite in pile order
        with open(a.out, "w") as g:
            g.write("".join(json.dumps(r) + "\n" for r in recs))
    out = {"bench": "alc", "config": a.config, "alc": a.alc, "positions": a.positions, **summarize(recs),
           "workers": workers, "wall_s": round(time.perf_counter() - t0, 1),
           "wall_s_per_loading": round((time.perf_counter() - t0) / max(len(recs), 1), 2)}
    print(json.dumps(out), flush=True)
    return 0
