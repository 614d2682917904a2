import json, sys, time, os
from soil_mpm import runtime, scenarios
runtime.init(threads=1)
_load = scenarios.load_soil_config
rake = float(sys.argv[1]); cfl = float(sys.argv[2])
def with_cfl(source="soil.yaml", preset=None, overrides=None, _c=cfl):
    over = dict(overrides or {})
    over["resolution"] = {**over.get("resolution", {}), "cfl": _c}
    return _load(source, preset=preset, overrides=over)
scenarios.load_soil_config = with_cfl
t = time.process_time()
r = scenarios.blade_cutting(width=1.0, depth=0.3, rake_deg=rake, friction_deg=35.0, speed=0.3, dx=0.05)
keep = {k: v for k, v in r.items() if isinstance(v, (int, float))}
print(json.dumps({"rake_deg": rake, "cfl": cfl, "keep": os.environ.get("LHD_KEEP", "1"), "cpu_s": round(time.process_time() - t, 1), **keep}), flush=True)
