"""`lhd bench vehicle`: physics steps per second of the loader alone (one core), as one JSON line.

The machine drives in the drift in 1st gear at part throttle, forward and back (direction flips
every 8 s), while lifting, tilting and steering back and forth; commands change every 4 physics
steps, as with 16 Hz control at dt = 1/64 s. Wheel-slip and wall-contact checks run every step,
the lidar once per control step. `physics_steps_per_s` is wall-clock: taken while other
processes share the cores it is a lower bound (the line reports the 1-minute load average);
`physics_steps_per_cpu_s` divides by this process's CPU time, i.e. the rate on one core of its own.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time


def run(steps: int = 4000, world: str = "drift") -> dict:
    from .loader import Loader
    L = Loader(world=world)
    t_build = time.perf_counter()
    L.reset()
    t_build = time.perf_counter() - t_build
    n = 0
    t0 = time.perf_counter()
    c0 = time.process_time()
    while n < steps:
        k = n // 4
        s = math.sin(0.05 * k)
        thr = 0.5 if (k // 128) % 2 == 0 else -0.5
        L.set_command(thr, 0.1 * s, 0.2 * math.cos(0.07 * k), 0.1 * s)
        L.step_physics(4)
        L.pop_control_step()
        L.lidar()
        n += 4
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {"bench": "vehicle", "physics_steps_per_s": round(n / wall, 1),
            "physics_steps_per_cpu_s": round(n / cpu, 1), "steps": n, "dt": L.dt,
            "sim_time_s": round(n * L.dt, 3), "realtime_factor": round(n * L.dt / wall, 1),
            "reset_s": round(t_build, 4), "world": world, "structure": {k: v for k, v in L.structure().items()
                                                                          if k in ("bodies", "joints")},
            "cpu": platform.processor() or platform.machine(), "load_avg_1min": round(os.getloadavg()[0], 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="lhd bench vehicle", description=__doc__)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--world", choices=["drift", "flat"], default="drift")
    a = ap.parse_args(argv)
    print(json.dumps(run(a.steps, a.world)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
