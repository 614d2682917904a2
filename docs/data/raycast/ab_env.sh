#!/bin/sh
# `lhd bench env --modes single`, the code before the heightfield caster (a worktree of 180855f at /tmp/wt_old)
# and after it (this checkout), alternated; one JSON line a run into $OUT (default docs/data/raycast/ab_env.jsonl).
# Run from the checkout: sh docs/data/raycast/ab_env.sh [pairs]
set -e
PAIRS=${1:-4}
OUT=${OUT:-docs/data/raycast/ab_env.jsonl}
PY=$PWD/.venv/bin/python
export TI_OFFLINE_CACHE_FILE_PATH=$PWD/.cache/taichi MPLBACKEND=Agg
for k in $(seq "$PAIRS"); do
  for side in old new; do
    dir=$PWD; [ "$side" = old ] && dir=/tmp/wt_old
    load=$(cut -d' ' -f1 /proc/loadavg)
    res=$(cd "$dir" && "$PY" -m lhd_taichi.cli bench env --modes single 2>/dev/null | tail -1)
    echo "{\"pair\": $k, \"code\": \"$side\", \"load1\": $load, \"bench\": $res}" >> "$OUT"
  done
done
