"""`lhd bench soil`: MPM throughput for a settled default pile with a bucket digging into it.

Prints one JSON line: particles, active_particles (mean during the dig), particle_substeps_per_s
(all particles x substeps / wall s: the effective rate, sleepers included),
active_particle_substeps_per_s, realtime_factor (simulated s per wall s), threads,
peak_rss_mb and context. Pile generation/settling (cached under .cache/piles) and kernel
compilation are excluded from the timing and reported separately.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

import numpy as np


def run(preset: str = "train", seconds: float = 2.0, speed: float = 1.6, n_envs: int = 1, control_dt: float = 0.02,
        threads: int | None = None, shape: str = "convex", sleep: bool = True) -> dict:
    from . import runtime
    rt = runtime.init(threads=threads)
    from . import piles
    from .config import load_soil_config
    from .solver import MPMSolver
    from .tools import make_bucket
    t_setup = time.time()
    cfg = load_soil_config(preset=preset, overrides={"sleep": {"enabled": bool(sleep)}})
    mp = int(1.15 * cfg.pile.mass / (cfg.material.density - cfg.material.density_spread) /
             (cfg.resolution.dx ** 3 / cfg.resolution.particles_per_cell))
    s = MPMSolver(n_envs, mp, cfg)
    for e in range(n_envs):
        piles.default_pile(s, e, shape)
    bucket = make_bucket()
    s.set_tool_geometry(bucket)
    yc, xe = s.pile_edge(0)
    x0 = float(np.nanmin(xe)) - 0.4
    pos = np.tile([x0, 0.0, 0.08], (n_envs, 1))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n_envs, 1))
    vel = np.tile([speed, 0.0, 0.0], (n_envs, 1))
    s.set_tool_state(pos, quat, vel)
    s.step(control_dt)  # compile everything
    s.set_tool_state(pos, quat, vel)
    setup_s = time.time() - t_setup
    n_steps = int(round(seconds / control_dt))
    subs, act, forces = 0, [], []
    t0 = time.perf_counter()
    c0 = time.process_time()
    for i in range(n_steps):
        r = s.step(control_dt)
        subs += r.substeps
        forces.append(r.force[0])
        if i % 10 == 0:
            act.append(s.active_count())
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    npart = s.particle_count()
    pos_w, q_w = s.tool_pose(0)
    from .tools import hull_world
    m_in = s.mass_in_hull(0, hull_world(bucket, pos_w, q_w))
    forces = np.array(forces)
    return {
        "bench": "soil", "preset": preset, "n_envs": n_envs, "particles": npart,
        "active_particles": int(np.mean(act)) if act else 0,
        "particle_substeps_per_s": round(npart * subs / wall),
        "active_particle_substeps_per_s": round(float(np.mean(act)) * subs / wall) if act else 0,
        "realtime_factor": round(seconds / wall, 3),
        "substeps_per_s_wall": round(subs / wall, 1), "substep_dt": round(seconds / subs, 6),
        "simulated_s": seconds, "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
        "cpu_utilisation": round(cpu / wall, 2), "tool_speed": speed,
        "threads": rt["threads"], "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "setup_s": round(setup_s, 2), "sleeping": bool(sleep), "dx": cfg.resolution.dx,
        "ppc": list(cfg.resolution.ppc), "lattice": cfg.resolution.lattice, "bucket_mass_kg": round(m_in, 1),
        "mean_force_last_0.5s_N": [round(float(v), 1) for v in forces[-int(0.5 / control_dt):].mean(axis=0)],
        "cpu_count": os.cpu_count(), "load_avg_1min": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="lhd bench soil", description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="train", choices=["train", "train_fast", "fidelity"])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds of digging")
    ap.add_argument("--speed", type=float, default=1.6, help="tool speed, m/s")
    ap.add_argument("--envs", type=int, default=1)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--shape", default="convex")
    ap.add_argument("--no-sleep", action="store_true", help="disable sleeping particles")
    a = ap.parse_args(argv)
    res = run(a.preset, a.seconds, a.speed, a.envs, threads=a.threads, shape=a.shape, sleep=not a.no_sleep)
    print(json.dumps(res))
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
