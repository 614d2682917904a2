#!/bin/sh
# `lhd bench env --modes process` with 2, 4 and 3 one-thread worker processes on this 2-core machine, alternated;
# one JSON line a run into $OUT (default docs/data/raycast/process_workers.jsonl). sh docs/data/raycast/process_workers.sh [rounds]
set -e
OUT=${OUT:-docs/data/raycast/process_workers.jsonl}
export TI_OFFLINE_CACHE_FILE_PATH=$PWD/.cache/taichi MPLBACKEND=Agg
for k in $(seq "${1:-2}"); do
  for n in 2 4 3; do
    load=$(cut -d' ' -f1 /proc/loadavg)
    res=$(.venv/bin/lhd bench env --modes process --process-envs "$n" 2>/dev/null | tail -1)
    echo "{\"round\": $k, \"workers\": $n, \"load1\": $load, \"bench\": $res}" >> "$OUT"
  done
done
