"""State hashes that tell whether a solver change keeps the bits: (1) tests/soil/test_threads.py's small dig,
(2) the settled train_fast convex pile, (3) `lhd bench soil`'s push on it (256 steps of 1/128 s at 1.6 m/s).
Usage: python docs/data/soil_probe/state_hash.py [threads] [forces.npy]  (saves the per-step forces)."""
import hashlib, sys, time
from pathlib import Path
import numpy as np
ROOT = Path(__file__).resolve().parents[3]
sys.path.insert(0, str(ROOT)); sys.path.insert(0, str(ROOT / "tests" / "soil"))
from soil_mpm import runtime
rt = runtime.init(threads=int(sys.argv[1]) if len(sys.argv) > 1 else 1)
from test_zone import small_dig_state
from soil_mpm.config import load_soil_config
from soil_mpm.solver import MPMSolver
from soil_mpm import piles
from soil_mpm.tools import make_bucket
from lhd_common.drift import load_drift
def H(*arrs):
    h = hashlib.sha256()
    for a in arrs: h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()[:16]
act, f, d = small_dig_state(steps=24)
print("smalldig", int(act.max()), H(act, f, d["x"], d["stress"], d["state"]))
cfg = load_soil_config(preset="train_fast")
s = MPMSolver(1, 20000, cfg, load_drift()); t = time.time(); piles.default_pile(s, 0, "convex"); print("pile s", round(time.time() - t, 1))
d = s.export(0); print("pile", H(d["x"], d["stress"], d["state"]))
s.set_tool_geometry(make_bucket())
yc, xe = s.pile_edge(0); x0 = float(np.nanmin(xe)) - 0.4
q = np.array([[0, 0, 0, 1.]]); v = np.array([[1.6, 0, 0]]); s.set_tool_state(np.array([[x0, 0, 0.08]]), q, v)
s.step(1 / 128)
F = []; t = time.perf_counter()
for i in range(256):
    p = s.tool_pose(0)[0][None]; s.set_tool_state(p, q, v); r = s.step(1 / 128); F.append(r.force[0])
w = time.perf_counter() - t
d = s.export(0)
print("push", s.active_count(), H(np.array(F), d["x"], d["stress"], d["state"]), "wall", round(w, 3))
if len(sys.argv) > 2:
    np.save(sys.argv[2], np.array(F))
