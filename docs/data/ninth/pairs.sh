#!/bin/bash
# Alternate `lhd bench env --set preset=train` (single + process) between this checkout and an older commit's
# worktree (OLD, default /tmp/wt_old), N times each; JSON lines and load averages under $OUT.
# Usage (from the repository root): OLD=/tmp/wt_old OUT=docs/data/ninth/pairs N=3 bash docs/data/ninth/pairs.sh
set -u
OLD=${OLD:-/tmp/wt_old}; OUT=${OUT:-docs/data/ninth/pairs}; N=${N:-3}; MODES=${MODES:-single,process}
NEW=$(pwd); PY=$NEW/.venv/bin/python
mkdir -p "$OUT"
export TI_OFFLINE_CACHE_FILE_PATH=$NEW/.cache/taichi MPLBACKEND=Agg
for i in $(seq 1 "$N"); do
  for side in new old; do
    dir=$NEW; [ "$side" = old ] && dir=$OLD
    uptime >> "$OUT/uptime.txt"
    (cd "$dir" && PYTHONPATH=$dir $PY -c "from lhd_taichi.cli import main; import sys; sys.exit(main(sys.argv[1:]))" \
        bench env --set preset=train --modes "$MODES" 2>/dev/null | tail -1) >> "$OUT/$side.jsonl"
  done
done
$PY - "$OUT" <<'PYEOF'
import json, sys
out = sys.argv[1]
for side in ("new", "old"):
    rows = [json.loads(l) for l in open(f"{out}/{side}.jsonl") if l.strip()]
    print(side, "single", [r.get("single", {}).get("realtime_factor") for r in rows],
          "process", [r.get("process", {}).get("realtime_factor_aggregate") for r in rows],
          "worker ms", [r.get("process", {}).get("worker_step_ms", {}).get("mean") for r in rows])
PYEOF
