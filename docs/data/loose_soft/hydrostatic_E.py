"""The hydrostatic layer of tests/soil/test_validation.py at another Young modulus (argv: E [Pa], preset [, cfl]),
its cell-layer profile printed. From the repository root."""
import sys, numpy as np
from soil_mpm import runtime
runtime.init(threads=1)
from soil_mpm import scenarios
E = float(sys.argv[1]); preset = sys.argv[2]
orig = scenarios._slab_world
def sw(*a, **k):
    m = dict(k.get("material") or {}); m["youngs_modulus"] = E; k["material"] = m
    if len(sys.argv) > 3: k["resolution"] = {"cfl": float(sys.argv[3])}
    return orig(*a, **k)
scenarios._slab_world = sw
r = scenarios.hydrostatic(height=1.6, dx=0.1, preset=preset)
print("E", E, preset, "max_rel", round(r["max_rel_error"], 4), "mean", round(r["mean_rel_error"], 4))
for h, s_, e in zip(r["height_m"], r["sigma_zz_pa"], r["expected_pa"]):
    print("  z %.3f sig %.0f exp %.0f err %+.3f" % (h, s_, e, (s_ - e) / e))
