"""What this machine's cores deliver right now: a fixed CPU-bound loop timed on one core alone, then on every allowed
core at once (the benches print it beside their figures).

Why: the project's 2-core VMs swing between spells. On the same code the soil bench's one-thread dig took 8.3-9 ms a
control step in some and 12-21 ms in others (docs/data/ninth), with the load average near zero and no steal time in
/proc/stat. A load average cannot tell such a spell; this probe can: `loop_ms_one` grows when the host slows one
core, and `core_scaling` (the cores' combined rate against one core alone: 2.0 = two full cores) falls when the
second core is not really there. Two worker processes cannot run faster in aggregate than one core times
`core_scaling`, so a vector env's figure means little without it.

The loop is pure Python integer arithmetic (no memory traffic, no libraries): the same instructions on every run.
Each process starts its loop at one agreed wall-clock instant, so the interpreters' start-up is not timed and the
loops overlap. Costs about a second.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

#: iterations of the probe's loop (about 0.08 s on one core of the project's VMs)
LOOP = 2_000_000

_CHILD = """
import sys, time
start, n = float(sys.argv[1]), int(sys.argv[2])
while time.time() < start:
    pass
def loop(n):
    s = 0
    for i in range(n):
        s += i * i
    return s
t = time.perf_counter()
loop(n)
print(time.perf_counter() - t)
"""


def _cpus() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _loops(k: int, n: int) -> list[float]:
    """Run the loop in k processes at once; each one's own seconds."""
    start = time.time() + 0.15 + 0.03 * k  # every child is up and spinning on the clock by then
    ps = [subprocess.Popen([sys.executable, "-S", "-c", _CHILD, repr(start), str(n)], stdout=subprocess.PIPE,
                           text=True) for _ in range(k)]
    out = []
    for p in ps:
        so, _ = p.communicate(timeout=60)
        if p.returncode != 0:
            raise RuntimeError(f"host probe: a probe process failed (exit {p.returncode})")
        out.append(float(so.strip()))
    return out


def probe(rounds: int = 3, n: int = LOOP) -> dict:
    """`rounds` alternations of the loop on one core, then on every allowed core at once. Returns ms of the loop alone
    (`loop_ms_one`, median), the slowest process's ms with every core busy (`loop_ms_all`, median) and
    `core_scaling` = cores x loop_ms_one / loop_ms_all (how many cores' worth the machine gave)."""
    if not (isinstance(rounds, int) and rounds >= 1):
        raise ValueError(f"host probe: rounds must be an integer >= 1, got {rounds!r}")
    k = _cpus()
    one, every = [], []
    for _ in range(rounds):
        one.append(_loops(1, n)[0])
        every.append(max(_loops(k, n)))
    t1, tk = statistics.median(one), statistics.median(every)
    return {"cores": k, "loop_ms_one": round(1e3 * t1, 1), "loop_ms_all": round(1e3 * tk, 1),
            "core_scaling": round(k * t1 / tk, 2)}


def main(argv: list[str] | None = None) -> int:
    """`lhd bench host`: the probe's JSON line (run it before and after a benchmark to see the host's spell)."""
    ap = argparse.ArgumentParser(prog="lhd bench host", description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="alternations of one core and all cores (default 3)")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {a.rounds}")
    print(json.dumps({"bench": "host", **probe(a.rounds), "load_avg_1min": round(os.getloadavg()[0], 2)}), flush=True)
    return 0
