#!/bin/bash
# 23 Dec, a quiet machine (issue 13's jobs done): the pile-size pair of issue 10 (350 t against 700 t, the same toe
# height, the larger pile twice as long), alternated, each the median of $REPEAT pushes; then (REST=1) the train
# bench and the one-environment env bench for the note. Run as: pile.sh (rounds 1 2, 3 pushes, the rest), then
# ROUNDS="3 4" REPEAT=5 REST=0 pile.sh.
cd /work/main
export TI_OFFLINE_CACHE_FILE_PATH=$PWD/.cache/taichi MPLBACKEND=Agg
O=${OUT:-/work/main/docs/data/bench_23dec}
L=/work/main/.venv/bin/lhd
uptime >> $O/uptime.txt
for k in ${ROUNDS:-1 2}; do
  $L bench soil --x-min 10 --pile-depth 9 --pile-mass 350000 --no-compare --repeat ${REPEAT:-3} > $O/pile350_$k.json 2>/dev/null
  uptime >> $O/uptime.txt
  $L bench soil --x-min 10 --pile-depth 18 --pile-mass 700000 --no-compare --repeat ${REPEAT:-3} > $O/pile700_$k.json 2>/dev/null
  uptime >> $O/uptime.txt
done
[ "${REST:-1}" = 1 ] || exit 0
$L bench soil --repeat 3 > $O/soil_train_repeat3.json 2>/dev/null
uptime >> $O/uptime.txt
$L bench env --modes single > $O/env_single.json 2>/dev/null
uptime >> $O/uptime.txt
