"""`python -m vehicle.figures`: the machine's measured data-sheet figures, as one JSON object.

Top speed per gear (flat floor, full throttle), boom raise / lower and bucket dump times (engine
at full throttle in neutral), lift breakout force (rear frame anchored, frictionless slab 0.12 m
above the cutting edge), tilt breakout (same slab, tilt cylinder curling), static axle loads,
cylinder strokes from the pin kinematics, bucket volume. Takes ~10 s.
"""
from __future__ import annotations

import json
import math

import numpy as np

from .loader import Loader


def _neutral_rev(L, n=64):
    L.set_gear(0)
    L.set_command(1.0)
    for _ in range(n):
        L.step_physics()


def top_speeds():
    out = []
    for g in (1, 2, 3, 4):
        L = Loader(world="flat", start_pose=[0, 0, 0])
        L.set_gear(g)
        L.set_command(1.0)
        for _ in range(int(40 / L.dt)):
            L.step_physics()
        out.append(round(3.6 * L.forward_speed(), 2))
        L.close()
    return out


def hydraulic_times():
    L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 0.0, "start_bucket_deg": 20.0})
    _neutral_rev(L)
    top = math.radians(L.cfg.chassis.boom_range_deg)
    lo, hi = (math.radians(v) for v in L.cfg.chassis.bucket_range_deg)

    def run(cmd, cond):
        L.set_command(1.0, *cmd)
        t = 0.0
        while not cond() and t < 30:
            L.step_physics()
            t += L.dt
        return round(t, 2)
    raise_t = run((10.0, 0.0), lambda: L.boom_angle >= top - math.radians(0.5))
    run((0.0, -10.0), lambda: L.bucket_angle <= lo + math.radians(0.5))
    curl_t = run((0.0, 10.0), lambda: L.bucket_angle >= hi - math.radians(0.5))
    dump_t = run((0.0, -10.0), lambda: L.bucket_angle <= lo + math.radians(0.5))
    lower_t = run((-10.0, 0.0), lambda: L.boom_angle <= math.radians(0.5))
    L.close()
    return {"boom_raise_s": raise_t, "boom_lower_s": lower_t, "bucket_curl_at_top_s": curl_t, "bucket_dump_at_top_s": dump_t}


def breakout(tilt=False):
    L = Loader(world="flat", start_pose=[0, 0, 0], overrides={"start_boom_deg": 0.0, "start_bucket_deg": 0.0})
    _neutral_rev(L)
    L.anchor_rear_frame()
    tip = L.bucket_tip()
    ob = L.add_static_box([tip[0] + 1.0, 0.0, tip[2] + 0.12 + 1.0], [1.2, 2.5, 1.0], friction=0.0)
    L.set_command(1.0, lift=0.0 if tilt else 1.0, tilt=1.0 if tilt else 0.0)
    f = []
    for i in range(128):
        L.step_physics()
        if i >= 96:
            f.append(sum(c[9] for c in L.bc.getContactPoints(L.body, ob)))
    L.close()
    return round(float(np.mean(f)) / 1e3, 1)


def static():
    L = Loader(world="flat")
    _neutral_rev(L, 128)
    L.set_command(0.0)
    loads = np.zeros(4)
    for _ in range(64):
        L.step_physics()
        loads += L.wheel_loads() / 64
    ch = L.cfg.chassis
    qs = np.linspace(0, math.radians(ch.boom_range_deg), 31)
    ths = np.linspace(*(math.radians(v) for v in ch.bucket_range_deg), 31)
    lift = [L.lift_kin.length(q) for q in qs]
    tilt = [L.zbar.length(q, t) for q in qs for t in ths]
    art = math.radians(ch.articulation_limit_deg)
    st = [L.steer_kin.lengths(a)[0] for a in np.linspace(-art, art, 31)]
    s = L.structure()
    L.close()
    return {"axle_load_front_kN": round(loads[:2].sum() / 1e3, 1), "axle_load_rear_kN": round(loads[2:].sum() / 1e3, 1),
            "front_fraction": round(loads[:2].sum() / loads.sum(), 3),
            "lift_cylinder_m": [round(min(lift), 3), round(max(lift), 3)],
            "tilt_cylinder_m": [round(min(tilt), 3), round(max(tilt), 3)],
            "steer_cylinder_m": [round(min(st), 3), round(max(st), 3)], **s}


def main(argv=None) -> int:
    out = {"top_speed_kmh": top_speeds(), **hydraulic_times(), "lift_breakout_kN": breakout(False),
           "tilt_breakout_kN": breakout(True), **static()}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
