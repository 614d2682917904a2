"""Blade (dx, speed, rake) at several CFL with tool overrides: python blade2.py DX SPEED RAKE 'json tool overrides' CFL..."""
import json, sys, time
from soil_mpm import runtime, scenarios
runtime.init(threads=1)
dx, speed, rake = map(float, sys.argv[1:4]); tov = json.loads(sys.argv[4])
orig = scenarios._slab_world
for cfl in map(float, sys.argv[5:]):
    def patched(*a, tool=None, **k):
        from soil_mpm.config import load_soil_config
        t = dict(tool or {}); t.update(tov)
        real_load = scenarios.load_soil_config
        def load(preset, overrides):
            overrides = dict(overrides); overrides.setdefault("resolution", {})
            overrides["resolution"] = {**overrides.get("resolution", {}), "cfl": cfl}
            return real_load(preset=preset, overrides=overrides)
        scenarios.load_soil_config = load
        try:
            return orig(*a, tool=t, **k)
        finally:
            scenarios.load_soil_config = real_load
    scenarios._slab_world = patched
    t = time.process_time()
    import os; r = scenarios.blade_cutting(width=1.0, depth=float(os.environ.get("DEPTH", "0.3")), rake_deg=rake, friction_deg=35.0, speed=speed, dx=dx, preset=os.environ.get("PRESET", "fidelity"))
    print(json.dumps({"preset": os.environ.get("PRESET", "fidelity"), "depth": float(os.environ.get("DEPTH", "0.3")), "dx": dx, "speed": speed, "rake": rake, "tool": tov, "cfl": cfl, "fh": round(r["horizontal_force_n"], 1),
                      "fv": round(r["vertical_force_n"], 1), "ratio_q": round(r["horizontal_force_n"] / r["fee_surcharged_horizontal_force_n"], 3), "vratio_q": round(r["vertical_force_n"] / r["fee_surcharged_vertical_force_n"], 3),
                      "cut": round(r["cut_depth_m"], 3), "q": round(r["surcharge_pa"], 1), "cpu": round(time.process_time() - t, 1)}), flush=True)
