"""The validation's blade at the coupled world's grid (dx 0.32 m) instead of dx 0.05 m: a 0.96 m cut (3 cells),
quasi-2D, φ 35°, δ = atan 0.3, density 2000 kg/m³, against the surcharged earthmoving equation, at several CFL numbers.

    python docs/data/soil_probe/blade_train_grid.py [--preset train_fast] [--speed 0.3] [--rakes 90 60 45 30] [--cfl 0.5 0.8]

One JSON line per (rake, CFL) on stdout. One Taichi thread."""
import argparse
import json
import time

from soil_mpm import runtime, scenarios

p = argparse.ArgumentParser()
p.add_argument("--preset", default="train_fast")
p.add_argument("--dx", type=float, default=0.32)
p.add_argument("--depth", type=float, default=0.96)
p.add_argument("--speed", type=float, default=0.3)
p.add_argument("--rakes", type=float, nargs="+", default=[90.0, 60.0, 45.0, 30.0])
p.add_argument("--cfl", type=float, nargs="+", default=[0.5])
a = p.parse_args()
runtime.init(threads=1)
for rake in a.rakes:
    for cfl in a.cfl:
        t = time.process_time()
        r = scenarios.blade_cutting(width=1.0, depth=a.depth, rake_deg=rake, friction_deg=35.0, speed=a.speed,
                                    preset=a.preset, dx=a.dx, cfl=cfl)
        print(json.dumps({"preset": a.preset, "dx": a.dx, "depth": a.depth, "speed": a.speed, "rake": rake, "cfl": cfl,
                          "fh": round(r["horizontal_force_n"], 1), "fv": round(r["vertical_force_n"], 1),
                          "ratio_q": round(r["horizontal_force_n"] / r["fee_surcharged_horizontal_force_n"], 3),
                          "vratio_q": round(r["vertical_force_n"] / r["fee_surcharged_vertical_force_n"], 3),
                          "cut": round(r["cut_depth_m"], 3), "q": round(r["surcharge_pa"], 1),
                          "cpu": round(time.process_time() - t, 1)}), flush=True)
