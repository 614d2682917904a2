"""The validation's blade (1 m wide, 0.3 m cut, 0.3 m/s, phi 35 deg, dx 0.05 m) at two CFL numbers: does the cut
force depend on the substep as the bench's bucket push does (docs/soil_mpm.md, known defects)? One JSON line per
run: python docs/data/soil_probe/blade_cfl.py [RAKE ...]; CFLS="0.7" (comma-separated) sets the CFL numbers (default
0.25,0.5); LHD_KEEP, if set, is recorded (the affine-damping experiment, docs/data/cfl_study/affine_keep)."""
import json
import os
import sys
import time

from soil_mpm import runtime, scenarios

runtime.init(threads=1)
_load = scenarios.load_soil_config
for rake in [float(a) for a in sys.argv[1:]] or [90.0, 60.0]:
    for cfl in [float(c) for c in os.environ.get("CFLS", "0.25,0.5").split(",")]:
        def with_cfl(source="soil.yaml", preset=None, overrides=None, _c=cfl):
            over = dict(overrides or {})
            over["resolution"] = {**over.get("resolution", {}), "cfl": _c}
            return _load(source, preset=preset, overrides=over)
        scenarios.load_soil_config = with_cfl
        t = time.process_time()
        r = scenarios.blade_cutting(width=1.0, depth=0.3, rake_deg=rake, friction_deg=35.0, speed=0.3, dx=0.05)
        keep = {k: v for k, v in r.items() if isinstance(v, (int, float))}
        extra = {"keep": os.environ["LHD_KEEP"]} if "LHD_KEEP" in os.environ else {}
        print(json.dumps({"rake_deg": rake, "cfl": cfl, **extra, "cpu_s": round(time.process_time() - t, 1), **keep}), flush=True)
