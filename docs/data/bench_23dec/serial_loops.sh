#!/bin/bash
# 23 Dec: the serial loops against the thread pool's schedule in a one-Taichi-thread process, alternated in pairs.
# One MuckingEnv (configs/env.yaml) under the ALC: 64 control steps to the pile, then 96 of the dig timed by CPU time.
cd "$(dirname "$0")/../../.." && source .venv/bin/activate
export MPLBACKEND=Agg OMP_NUM_THREADS=1
for r in 1 2 3 4 5 6 7; do
  for s in 0 1; do LHD_TI_SERIAL_LOOPS=$s python docs/data/bench_23dec/cpu_env_step.py 2>/dev/null | tail -1; done
done
