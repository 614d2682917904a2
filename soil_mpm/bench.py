"""`lhd bench soil`: MPM throughput for a settled default pile with a bucket digging into it.

Prints one JSON line: particles, active_particles (mean during the dig), particle_substeps_per_s
(all particles x substeps / wall s: the effective rate, terrain included),
active_particle_substeps_per_s, realtime_factor (simulated s per wall s), threads,
peak_rss_mb and context. The bucket is pushed at `--speed` into the pile's toe in soil steps
of `--step` s (default 1/128 s, the coupled world's physics step), its pose set before every
step as the world does. Pile generation/settling (cached under .cache/piles) and kernel
compilation are excluded from the timing and reported separately.

Unless `--no-compare`, the same push is run again with the active zone off (every particle
simulated: the solver without terrain) and the JSON's `zone_off` entry gives its bucket mass,
mean push force and realtime factor beside the zone's (`zone_vs_off`: ratios).

Unless `--no-host-probe`, `host` gives what the cores delivered just after the runs (lhd_common/host.py: a fixed
loop's ms on one core and `core_scaling`), since the project's VMs swing by 2x between spells at the same load.

`--repeat N` times the same push N times, each from the same settled pile reloaded: `realtime_factor` is then the
median of the N runs (`realtime_factor_runs` lists them), since on a shared machine one 1-second push varies by a
third (docs/soil_mpm.md, "Measured"); the N runs compute the same thing, so their bucket masses must agree to the bit
(the bench stops with an error if they do not: a determinism check for free).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import numpy as np


def _push(s, bucket, n_envs, speed, step, seconds):
    """Push the bucket at `speed` into the toe of env 0..n-1's pile; returns the timing record."""
    from .tools import hull_world
    yc, xe = s.pile_edge(0)
    x0 = float(np.nanmin(xe)) - 0.4
    pos = np.tile([x0, 0.0, 0.08], (n_envs, 1))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n_envs, 1))
    vel = np.tile([speed, 0.0, 0.0], (n_envs, 1))
    # compile every kernel (the zone's check substeps included) outside the timing
    t_c = time.time()
    s.set_tool_state(pos, quat, vel)
    for _ in range(max(2, int(0.1 / step))):
        s.step(step)
    compile_s = time.time() - t_c
    s.set_tool_state(pos, quat, vel)
    n_steps = int(round(seconds / step))
    subs, act, forces = 0, [], []
    t0, c0 = time.perf_counter(), time.process_time()
    for i in range(n_steps):
        p = np.stack([s.tool_pose(e)[0] for e in range(n_envs)])
        s.set_tool_state(p, quat, vel)
        r = s.step(step)
        subs += r.substeps
        forces.append(r.force[0])
        if i % 8 == 0:
            act.append(s.active_count())
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    pos_w, q_w = s.tool_pose(0)
    m_in = s.mass_in_hull(0, hull_world(bucket, pos_w, q_w))
    forces = np.array(forces)
    tail = forces[-max(1, int(round(0.5 / step))):].mean(axis=0)
    return {"wall": wall, "cpu": cpu, "subs": subs, "act": float(np.mean(act)), "mass": m_in,
            "force_tail": tail, "force_mean": forces.mean(axis=0), "compile_s": compile_s}


def run(preset: str = "train", seconds: float = 2.0, speed: float = 1.6, n_envs: int = 1, step: float = 1.0 / 128,
        threads: int | None = None, shape: str = "convex", sleep: bool = True, pile_mass: float | None = None,
        compare: bool = True, pile_depth: float | None = None, x_min: float | None = None,
        overrides: dict | None = None, repeat: int = 1) -> dict:
    """The bench's record; `overrides` (nested, e.g. {"resolution": {"cfl": 0.6}}) patch the preset's soil config
    (a wrong key is named by the config loader)."""
    from . import runtime
    rt = runtime.init(threads=threads)
    from . import piles
    from .config import load_soil_config
    from .solver import MPMSolver
    from .tools import make_bucket
    t_setup = time.time()
    over = dict(overrides or {})
    over["sleep"] = {**over.get("sleep", {}), "enabled": bool(sleep)}
    if pile_mass is not None:
        over["pile"] = {"mass": float(pile_mass)}
    if x_min is not None:
        over["domain"] = {"x_min": float(x_min)}
    cfg = load_soil_config(preset=preset, overrides=over)
    mp = int(1.15 * cfg.pile.mass / (cfg.material.density - cfg.material.density_spread) /
             (cfg.resolution.dx ** 3 / cfg.resolution.particles_per_cell))
    from dataclasses import replace
    from lhd_common.drift import load_drift
    drift = load_drift()
    if pile_depth is not None:  # a longer pile region (the drift's cross-section and face unchanged)
        drift = replace(drift, pile_depth=float(pile_depth))
        if drift.pile_start_x - 1.0 < cfg.domain.x_min:
            raise ValueError(f"--pile-depth {pile_depth} m reaches beyond the soil domain (x_min = {cfg.domain.x_min} m)")
    s = MPMSolver(n_envs, mp, cfg, drift)
    for e in range(n_envs):
        piles.default_pile(s, e, shape)
    bucket = make_bucket()
    s.set_tool_geometry(bucket)
    setup_s = time.time() - t_setup
    if not (isinstance(repeat, int) and repeat >= 1):
        raise ValueError(f"repeat must be an integer >= 1, got {repeat!r}")
    runs = []
    for k in range(repeat):
        if k:  # the same settled pile again (from the cache)
            for e in range(n_envs):
                piles.default_pile(s, e, shape)
        runs.append(_push(s, bucket, n_envs, speed, step, seconds))
        if runs[-1]["mass"] != runs[0]["mass"]:
            raise RuntimeError(f"bench soil: run {k + 1} of the same push loaded {runs[-1]['mass']} kg, run 1 "
                               f"{runs[0]['mass']} kg: the solver is not deterministic")
    walls = [q["wall"] for q in runs]
    r = dict(runs[0], wall=float(np.median(walls)), cpu=float(np.median([q["cpu"] for q in runs])))
    npart, subs, wall = s.particle_count(), r["subs"], r["wall"]
    out = {
        "bench": "soil", "preset": preset, "n_envs": n_envs, "particles": npart, "pile_t": round(cfg.pile.mass / 1e3, 1),
        "pile_depth_m": drift.pile_depth, "x_min_m": cfg.domain.x_min,
        "active_particles": int(r["act"]),
        "particle_substeps_per_s": round(npart * subs / wall),
        "active_particle_substeps_per_s": round(r["act"] * subs / wall),
        "realtime_factor": round(seconds / wall, 3),
        "wall_s_per_simulated_s": round(wall / seconds, 4),
        "substeps_per_s_wall": round(subs / wall, 1), "substep_dt": round(seconds / subs, 6),
        "simulated_s": seconds, "step_s": round(step, 6), "wall_s": round(wall, 3), "cpu_s": round(r["cpu"], 3),
        "cpu_utilisation": round(r["cpu"] / wall, 2), "tool_speed": speed,
        "threads": rt["threads"], "pinned_workers": rt.get("pinned_workers", 0), "setup_s": round(setup_s, 2), "compile_s": round(r["compile_s"], 2),
        "zone": bool(sleep), "zone_margin_m": cfg.sleep.zone_margin, "dx": cfg.resolution.dx,
        "youngs_modulus": cfg.material.youngs_modulus, "cfl": cfg.resolution.cfl,
        "substep_schedule": cfg.resolution.substep_schedule,
        "ppc": list(cfg.resolution.ppc), "lattice": cfg.resolution.lattice, "bucket_mass_kg": round(r["mass"], 1),
        "mean_force_N": [round(float(v), 1) for v in r["force_mean"]],
        "mean_force_last_0.5s_N": [round(float(v), 1) for v in r["force_tail"]],
    }
    if repeat > 1:
        out["repeat"] = repeat
        out["realtime_factor_runs"] = [round(seconds / w, 3) for w in walls]
    if compare and sleep:
        s.set_sleeping(False)
        for e in range(n_envs):
            piles.default_pile(s, e, shape)
        r0 = _push(s, bucket, n_envs, speed, step, seconds)
        out["zone_off"] = {"realtime_factor": round(seconds / r0["wall"], 3), "bucket_mass_kg": round(r0["mass"], 1),
                           "mean_force_N": [round(float(v), 1) for v in r0["force_mean"]],
                           "active_particles": int(r0["act"])}
        out["zone_vs_off"] = {"bucket_mass": round(r["mass"] / max(r0["mass"], 1e-9), 4),
                              "mean_push_force": round(float(r["force_mean"][0] / r0["force_mean"][0]), 4),
                              "speed_up": round(r0["wall"] / wall, 2)}
    out.update({"peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
                "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="lhd bench soil", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="train", choices=["train", "train_fast", "fidelity"])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds of digging")
    ap.add_argument("--speed", type=float, default=1.6, help="tool speed, m/s")
    ap.add_argument("--step", type=float, default=1.0 / 128,
                    help="soil step (s) between tool updates (the coupled world's physics_dt, configs/env.yaml)")
    ap.add_argument("--envs", type=int, default=1)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--shape", default="convex")
    ap.add_argument("--pile-mass", type=float, default=None, help="pile mass in kg (default: the config's)")
    ap.add_argument("--pile-depth", type=float, default=None,
                    help="length of the pile region along the drift, m (default: configs/drift.yaml's; 14 fits 700 t)")
    ap.add_argument("--x-min", type=float, default=None,
                    help="open end of the soil domain along the drift, m (default: configs/soil.yaml's)")
    ap.add_argument("--no-sleep", "--no-zone", dest="no_zone", action="store_true",
                    help="switch the active zone off (every particle simulated)")
    ap.add_argument("--no-compare", action="store_true", help="skip the zone-off comparison run")
    ap.add_argument("--repeat", type=int, default=1,
                    help="time the same push N times (the pile reloaded); realtime_factor is their median")
    ap.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE",
                    help="soil config overrides (dotted keys, e.g. resolution.cfl=0.6 material.youngs_modulus=3e6)")
    ap.add_argument("--no-host-probe", action="store_true",
                    help="skip the host probe after the runs (lhd_common/host.py: what the cores deliver)")
    a = ap.parse_args(argv)
    from lhd_common.config import ConfigError, parse_overrides
    try:
        overrides = parse_overrides(a.set)
    except ConfigError as e:
        ap.error(str(e))
    if a.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {a.repeat}")
    if a.pile_mass is not None and not (a.pile_mass > 0 and np.isfinite(a.pile_mass)):
        ap.error(f"--pile-mass must be a positive number of kg, got {a.pile_mass}")
    try:
        res = run(a.preset, a.seconds, a.speed, a.envs, a.step, threads=a.threads, shape=a.shape, sleep=not a.no_zone,
                  pile_mass=a.pile_mass, compare=not a.no_compare, pile_depth=a.pile_depth,
                  x_min=a.x_min, overrides=overrides, repeat=a.repeat)
    except ConfigError as e:
        print(f"lhd bench soil: {e}", file=sys.stderr)
        return 2
    if a.set:
        res["overrides"] = overrides
    if not a.no_host_probe:
        from lhd_common.host import probe
        res["host"] = probe()
    print(json.dumps(res))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
