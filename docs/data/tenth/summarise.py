"""The tenth sitting's series (docs/data/tenth/series/, written by series.sh): per point the host probe before and
the train preset's process mode (`host_before`, `host_end`) and the figures; then the points grouped by what the host delivered.

A point counts as "two full cores" when both probes around the train preset's process run found every core at full speed together
(loop_ms_all <= FULL_MS, the loop's time on one idle core in the fast spells being 64-83 ms)."""
import glob
import json
import statistics
import sys

FULL_MS = 90.0
folder = sys.argv[1] if len(sys.argv) > 1 else "docs/data/tenth/series"


def load(path):
    try:
        return json.load(open(path))
    except (OSError, ValueError):
        return None


def _minutes(hhmm):
    h, m = hhmm.split(":")
    return 60 * int(h) + int(m)


# windows in which other work ran beside the series (perturbed.txt: "HH:MM-HH:MM why"): a point (about 2 min from
# its stamp) that overlaps one is listed but left out of the groups
windows = []
try:
    for line in open(folder + "/perturbed.txt"):
        a, b = line.split()[0].split("-")
        windows.append((_minutes(a), _minutes(b)))
except OSError:
    pass

groups = {"two full cores": [], "less": []}
for f in sorted(glob.glob(folder + "/env_train_*.json")):
    d = load(f)
    if d is None or "host_end" not in d:
        continue
    fa = load(f.replace("env_train_", "env_fast_"))
    so = load(f.replace("env_train_", "soil_"))
    # the probe just before the process mode (points from 20:30 on; before: the one before the single mode) and after it
    hs, he = d["process"].get("host_before", d.get("host_start")), d["host_end"]
    row = {"train_single": d["single"]["realtime_factor"], "train_process": d["process"]["realtime_factor_aggregate"]}
    if fa:
        row.update(fast_single=fa["single"]["realtime_factor"], fast_process=fa["process"]["realtime_factor_aggregate"])
    if so and "realtime_factor" in so:
        row["soil"] = so["realtime_factor"]
    full = max(hs["loop_ms_all"], he["loop_ms_all"]) <= FULL_MS
    stamp = f.split("_")[-1][:6]
    t0 = 60 * int(stamp[:2]) + int(stamp[2:4]) + int(stamp[4:6]) / 60.0
    perturbed = any(t0 <= b and t0 + 2.0 >= a for a, b in windows)
    if not perturbed:
        groups["two full cores" if full else "less"].append(row)
    fast = (f" | train_fast single {fa['single']['realtime_factor']:5.2f} process "
            f"{fa['process']['realtime_factor_aggregate']:5.2f}") if fa else ""
    soil = f" | soil {so['realtime_factor']:5.2f}" if so and "realtime_factor" in so else ""
    print(f"{f.split('_')[-1][:6]}  host one {hs['loop_ms_one']:5.1f}/{he['loop_ms_one']:5.1f} all "
          f"{hs['loop_ms_all']:5.1f}/{he['loop_ms_all']:5.1f} ms | train single {row['train_single']:5.2f} process "
          f"{row['train_process']:5.2f} (worker {d['process']['worker_step_ms']['mean']:4.1f} ms){fast}{soil}"
          f"  {'FULL' if full else ''}{' (perturbed: left out)' if perturbed else ''}")
print()
for name, rows in groups.items():
    if not rows:
        continue
    parts = []
    for k in ("train_single", "train_process", "fast_single", "fast_process", "soil"):
        v = [r[k] for r in rows if k in r]
        if v:
            parts.append(f"{k} median {statistics.median(v):.2f} (min {min(v):.2f}, max {max(v):.2f}, {len(v)} points)")
    print(f"{name}: {len(rows)} points; " + "; ".join(parts))
