"""Blade force against the substep and the tool transfer: python runs/flip/blade_probe.py DX SPEED RAKE FLIP CFL..."""
import json, sys, time
from soil_mpm import runtime, scenarios
runtime.init(threads=1)
dx, speed, rake, flip = map(float, sys.argv[1:5])
for cfl in map(float, sys.argv[5:]):
    t = time.process_time()
    r = scenarios.blade_cutting(width=1.0, depth=0.3, rake_deg=rake, friction_deg=35.0, speed=speed, dx=dx, cfl=cfl, flip_blend=flip)
    print(json.dumps({"dx": dx, "speed": speed, "rake": rake, "flip": flip, "cfl": cfl, "fh": r["horizontal_force_n"], "fv": r["vertical_force_n"],
                      "ratio_q": r["horizontal_force_n"] / r["fee_surcharged_horizontal_force_n"],
                      "vratio_q": r["vertical_force_n"] / r["fee_surcharged_vertical_force_n"], "cut": r["cut_depth_m"], "cpu": time.process_time() - t}), flush=True)
