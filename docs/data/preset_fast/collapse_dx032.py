from soil_mpm import scenarios
import sys
for p in ("train", "train_fast"):
    for a in (1.0, 2.0):
        r = scenarios.column_collapse(a, friction_deg=30.0, dx=0.32, base_length=3.2, preset=p)
        print(p, "a", a, {k: round(float(v), 4) for k, v in r.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}, flush=True)
    r = scenarios.repose(50.0, preset=p, dx=0.32, height=3.2)
    print(p, "repose50", {k: round(float(v), 4) for k, v in r.items() if isinstance(v, (int, float))}, flush=True)
