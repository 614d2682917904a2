"""The hydrostatic layer of tests/soil/test_validation.py at another Young modulus (argv: E [Pa], preset), its particle
rows printed (mean sigma_zz of each row of 64 particles near the end wall, and the test's cell layer it falls in).
From the repository root: LHD_TI_THREADS=1 python docs/data/hydrostatic_rows/rows.py 1.5e6 train_fast"""
import sys, numpy as np
from soil_mpm import runtime
runtime.init(threads=1)
from soil_mpm import scenarios
E = float(sys.argv[1]); preset = sys.argv[2]
orig = scenarios._slab_world
def sw(*a, **k):
    m = dict(k.get("material") or {}); m["youngs_modulus"] = E; k["material"] = m
    return orig(*a, **k)
scenarios._slab_world = sw
cap = {}
orig_export = scenarios.MPMSolver.export
def export(self, env):
    d = orig_export(self, env); cap["d"] = d; cap["s"] = self; return d
scenarios.MPMSolver.export = export
r = scenarios.hydrostatic(height=1.6, dx=0.1, preset=preset)
print("E", E, "max_rel", round(r["max_rel_error"], 4), "scatter", round(r["particle_scatter"], 3))
d = cap["d"]; s = cap["s"]
x, z, szz = d["x"][:, 0], d["x"][:, 2], -d["stress"][:, 2, 2]
length = x.max()
near = x > length - 1.6
zn = z[near]; sn = szz[near]
# particle rows: cluster z values
order = np.argsort(zn); zs = zn[order]; ss = sn[order]
breaks = np.flatnonzero(np.diff(zs) > 0.01) + 1
rows = np.split(np.arange(len(zs)), breaks)
print("rows", len(rows))
for rw in rows:
    zc = zs[rw].mean(); sc = ss[rw].mean()
    print("  row z %.4f n %3d sigma %.0f  spread %.3f  layer %d" % (zc, len(rw), sc, zs[rw].std(), int(np.floor((zc - s.origin[2]) / 0.1 + 1e-6))))
