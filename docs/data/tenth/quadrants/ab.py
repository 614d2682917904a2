"""Taichi 1.7.4 against Quadrants 1.3.3 on the soil bench's dig (train preset, one thread each), alternated push by push:
two long-lived processes, each told in turn to run one 2 s push, so both sides meet the same spells of the host.
Usage (repository root): .venv/bin/python docs/data/tenth/quadrants/ab.py N > docs/data/tenth/quadrants/ab.txt"""
import os
import statistics
import subprocess
import sys

here = os.path.dirname(os.path.abspath(__file__))
n = int(sys.argv[1]) if len(sys.argv) > 1 else 20
env = dict(os.environ, LHD_TI_FAST_LAUNCH="0", LHD_TI_FRONTEND_MEMO="0", MPLBACKEND="Agg")
kids = {}
for side, cache in (("taichi", os.path.abspath(".cache/taichi")), ("quadrants", "/tmp/qdcache")):
    kids[side] = subprocess.Popen([sys.executable, os.path.join(here, "ab_child.py"), side], stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                                  env=dict(env, TI_OFFLINE_CACHE_FILE_PATH=cache))
for side, p in kids.items():
    while p.stdout.readline().strip() != "ready":
        pass
walls = {k: [] for k in kids}
for i in range(n):
    for side, p in (kids.items() if i % 2 == 0 else reversed(list(kids.items()))):
        p.stdin.write("go\n")
        p.stdin.flush()
        w, mass, fx = p.stdout.readline().split()
        walls[side].append(float(w))
        print(side, w, mass, fx, flush=True)
for p in kids.values():
    p.stdin.close()
    p.wait()
t, q = walls["taichi"], walls["quadrants"]
ratios = [a / b for a, b in zip(t, q)]
print(f"taichi median {statistics.median(t):.4f} s, quadrants median {statistics.median(q):.4f} s; "
      f"taichi/quadrants per pair: median {statistics.median(ratios):.3f}, min {min(ratios):.3f}, max {max(ratios):.3f}; "
      f"quadrants faster in {sum(r > 1 for r in ratios)} of {len(ratios)}")
