"""Print the tenth sitting's series (docs/data/tenth/series*/): per point the host probe and the figures."""
import glob
import json
import sys

rows = []
for f in sorted(glob.glob((sys.argv[1] if len(sys.argv) > 1 else "docs/data/tenth/series") + "/env_train_*.json")):
    try:
        d = json.load(open(f))
    except (OSError, ValueError):
        continue
    soil_f = f.replace("env_train_", "soil_")
    try:
        s = json.load(open(soil_f))
    except OSError:
        s = {}
    hs, he = d.get("host_start", {}), d.get("host_end", {})
    sh = s.get("host", {})
    try:
        fa = json.load(open(f.replace("env_train_", "env_fast_")))
        fast = f"| fast single {fa['single']['realtime_factor']:5.2f} process {fa['process']['realtime_factor_aggregate']:5.2f} "
    except (OSError, ValueError):
        fast = ""
    print(f"{f.split('_')[-1][:6]}  host scaling {hs.get('core_scaling')}/{he.get('core_scaling')}/{sh.get('core_scaling')} "
          f"loop {hs.get('loop_ms_one')}/{he.get('loop_ms_one')} ms | single {d['single']['realtime_factor']:6.2f} "
          f"process {d['process']['realtime_factor_aggregate']:6.2f} (worker {d['process']['worker_step_ms']['mean']:.1f} ms) "
          f"{fast}| soil {s.get('realtime_factor', float('nan')):6.2f}  load {d['load_avg_1m_start']}")
