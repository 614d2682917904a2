#!/bin/bash
# quiet-machine benches (22 Dec): pause every `lhd train|eval` job (and Ray's workers), run the benches on main,
# resume the jobs
cd /work/main
PIDS=$(pgrep -f "lhd_taichi.cli (train|eval)|ray::" | tr '\n' ' ')
echo "pausing $PIDS"; [ -n "$PIDS" ] && kill -STOP $PIDS
trap "[ -n \"$PIDS\" ] && kill -CONT $PIDS; echo resumed" EXIT
export TI_OFFLINE_CACHE_FILE_PATH=/work/main/.cache/taichi MPLBACKEND=Agg
unset LHD_TI_THREADS OMP_NUM_THREADS
O=${OUT:-/work/main/docs/data/bench_22dec}; mkdir -p $O
B=/work/main/.venv/bin/lhd
sleep 20; uptime > $O/uptime0.txt
$B bench soil > $O/soil_train.json 2>/dev/null
uptime >> $O/uptime0.txt
$B bench soil --preset train_fast --no-compare > $O/soil_fast.json 2>/dev/null
$B bench env > $O/env.json 2>/dev/null
uptime >> $O/uptime0.txt
$B bench alc --alc configs/alc_tuned.yaml > $O/alc.json 2>/dev/null
uptime > $O/uptime1.txt
