"""Two tasks of one parallel Taichi loop on a 2-core machine, unpinned and with the pool's workers pinned one per
core (soil_mpm/affinity.py). argv: none | pin. From the repository root:
    python docs/data/affinity/handoff.py none; python docs/data/affinity/handoff.py pin
Prints, per task length, the wall and CPU time of one launch (two tasks; serial would take twice one task)."""
import os
import sys
import time

os.environ["LHD_TI_PIN_THREADS"] = "1" if sys.argv[1] == "pin" else "0"
from soil_mpm import runtime  # noqa: E402

from soil_mpm.affinity import burn_kernel  # noqa: E402

rt = runtime.init(threads=2)
par = burn_kernel(2)  # one parallel loop of two tasks

par(10)
t = time.perf_counter()
par(200_000)
per_iter = (time.perf_counter() - t) / 200_000  # one task's cost per iteration (the two ran side by side or not)
print("pinned workers:", rt["pinned_workers"])
for n in (1000, 5000, 20000, 100000):
    reps = max(3, 2_000_000 // n)
    t, c = time.perf_counter(), time.process_time()
    for _ in range(reps):
        par(n)
    w, cc = (time.perf_counter() - t) / reps * 1e6, (time.process_time() - c) / reps * 1e6
    print(f"{n:7d} iterations a task: wall {w:8.1f} us, cpu {cc:8.1f} us a launch")
