#!/bin/bash
# One point of the tenth sitting's series: the train and train_fast presets' single and process figures (--repeat 3) with the host
# probe before and after (lhd_common/host.py). Usage: bash docs/data/tenth/series.sh OUTDIR
set -e
out=${1:-docs/data/tenth/series}
mkdir -p "$out"
export TI_OFFLINE_CACHE_FILE_PATH=$PWD/.cache/taichi MPLBACKEND=Agg
stamp=$(date -u +%H%M%S)
.venv/bin/lhd bench env --set preset=train --modes single,process --repeat 3 2>/dev/null | tail -1 > "$out/env_train_$stamp.json"
.venv/bin/lhd bench env --modes single,process --repeat 3 2>/dev/null | tail -1 > "$out/env_fast_$stamp.json"
.venv/bin/lhd bench soil --repeat 3 --no-compare 2>/dev/null | tail -1 > "$out/soil_$stamp.json"
echo "$stamp $(uptime)" >> "$out/uptime.txt"
