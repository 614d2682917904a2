"""One side of the Taichi / Quadrants alternation (ab.py): builds the bench's dig (train preset, one thread) once, then
for every "go" line on stdin reloads the settled pile and times the bench's 2 s push, printing its wall time and the
bucket's mass. With argv[1] == "quadrants", `taichi` is Quadrants (docs/data/tenth/quadrants/README.md)."""
import os
import sys
import time

if sys.argv[1] == "quadrants":
    sys.argv = [sys.argv[0]]
    exec(open(os.path.join(os.path.dirname(__file__), "shim.py")).read())
import numpy as np  # noqa: E402

from soil_mpm import bench, piles, runtime  # noqa: E402

runtime.init(threads=1)
from soil_mpm.config import load_soil_config  # noqa: E402
from soil_mpm.solver import MPMSolver  # noqa: E402
from soil_mpm.tools import make_bucket  # noqa: E402
from lhd_common.drift import load_drift  # noqa: E402

cfg = load_soil_config(preset="train", overrides={"sleep": {"enabled": True}})
mp = int(1.15 * cfg.pile.mass / (cfg.material.density - cfg.material.density_spread) /
         (cfg.resolution.dx ** 3 / cfg.resolution.particles_per_cell))
s = MPMSolver(1, mp, cfg, load_drift())
piles.default_pile(s, 0, "convex")
tool = make_bucket()
s.set_tool_geometry(tool)
bench._push(s, tool, 1, 1.6, 1.0 / 128, 2.0)  # compiles everything
print("ready", flush=True)
for line in sys.stdin:
    if line.strip() != "go":
        break
    piles.default_pile(s, 0, "convex")
    r = bench._push(s, tool, 1, 1.6, 1.0 / 128, 2.0)
    print(f"{r['wall']:.5f} {r['mass']:.1f} {r['force_mean'][0]:.1f}", flush=True)
