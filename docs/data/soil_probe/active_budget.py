"""Where a loading's active particles are (issue 10's budget): tuned-ALC loadings of one convex pile (random
targets, seed 5), and after every control step each active particle is counted as in the bucket's hull, in the
zone (the tool's bounding box + sleep.zone_margin) outside the hull, or outside the zone moving (>= v_sleep) or
slow (< v_sleep, waiting t_sleep to merge), and how many of the zone's would lie outside a zone made of the tool's
own (oriented, tool-frame) bounding box + the same margin; the soil's CPU seconds and substeps per control step are timed.
Usage (repository root): python docs/data/soil_probe/active_budget.py [LOADINGS] ['{"sleep": {...}}'] [OUT.json]
(the JSON: soil config overrides, e.g. '{"sleep": {"v_sleep": 0.05, "t_sleep": 0.1}}')."""
import json
import sys
import time

import numpy as np

from lhd_taichi.alc import ALC, load_alc_config, measurements_only
from lhd_taichi.config import load_env_config
from lhd_taichi.envs import MuckingEnv
from lhd_taichi.world import quat_to_matrix

n_loadings = int(sys.argv[1]) if len(sys.argv) > 1 else 3
overrides = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
out = sys.argv[3] if len(sys.argv) > 3 else "active_budget.json"
env_over = {"pile": {"loadings_per_pile": 4}}
if overrides:
    env_over["soil_overrides"] = {"pile": {"settle_time": 1.5, "rest_time": 0.5}, **overrides}
cfg = measurements_only(load_env_config("env_eval", env_over))
env = MuckingEnv(cfg, seed=0)
alc = ALC(load_alc_config("alc_tuned"), position_mode="random", target_range=cfg.target_y_range, seed=5).bind(env)
env.unwrapped.reset_pile(pile_shape="convex", seed=5)
world = env.unwrapped.world
soil = world.soil
step, acc = soil.step, {"cpu": 0.0, "substeps": 0}


def timed_step(*a, **k):
    c0 = time.process_time()
    r = step(*a, **k)
    acc["cpu"] += time.process_time() - c0
    acc["substeps"] += r.substeps
    return r


soil.step = timed_step
ext = []
for part in world.tool.parts:  # the tool's own (tool-frame) bounding box: the oriented zone a tighter test would use
    Rk = quat_to_matrix(np.asarray(part.quat, float))
    e_k = np.abs(Rk) @ np.asarray(part.half_extents, float)
    ext.append((np.asarray(part.center) - e_k, np.asarray(part.center) + e_k))
obb_lo, obb_hi = np.min([a for a, _ in ext], axis=0), np.max([b for _, b in ext], axis=0)
rows = []
for k in range(n_loadings):
    y = float(alc.choose_position(env=env)[0]) * cfg.target_y_range
    obs, _ = env.reset(seed=5 + k, options={"target_y": y})
    alc.reset(y)
    t = 0
    while True:
        acc.update(cpu=0.0, substeps=0)
        obs, r, te, tr, info = env.step(alc.act(obs))
        t += 1
        d = soil.export(0)
        act = d["state"] == 0
        pos, quat = world.vehicles[0].bucket_pose()
        loc = (d["x"] - pos) @ quat_to_matrix(quat)
        in_hull = world._in_bucket_mask(0, loc)
        lo = soil.t_lo.to_numpy()[0] - soil.zone_margin
        hi = soil.t_hi.to_numpy()[0] + soil.zone_margin
        in_zone = np.all((d["x"] >= lo) & (d["x"] <= hi), axis=1)
        in_obb = np.all((loc >= obb_lo - soil.zone_margin) & (loc <= obb_hi + soil.zone_margin), axis=1)
        moving = np.linalg.norm(d["v"], axis=1) >= soil.v_sleep
        rows.append({"loading": k, "step": t, "soil_cpu_s": acc["cpu"], "substeps": acc["substeps"],
                     "active": int(act.sum()), "in_bucket": int((act & in_hull).sum()),
                     "zone_not_bucket": int((act & in_zone & ~in_hull).sum()),
                     "zone_not_oriented_zone": int((act & in_zone & ~in_obb).sum()),
                     "outside_moving": int((act & ~in_zone & moving).sum()),
                     "outside_slow": int((act & ~in_zone & ~moving).sum())})
        if te or tr:
            break
    print(f"loading {k}: {t} steps, {info['mass']:.1f} kg", flush=True)
json.dump(rows, open(out, "w"))
rows = [r for r in rows if not (r["loading"] == 0 and r["step"] <= 3)]  # the first steps compile
n = np.array([r["substeps"] for r in rows], float)
tot = sum(r["active"] * s for r, s in zip(rows, n))
print("mean active per substep", round(tot / n.sum()), "soil CPU s", round(sum(r["soil_cpu_s"] for r in rows), 2))
for key in ("in_bucket", "zone_not_bucket", "zone_not_oriented_zone", "outside_moving", "outside_slow"):
    print(f"{key}: {sum(r[key] * s for r, s in zip(rows, n)) / tot:.3f} of the active particle-substeps")
