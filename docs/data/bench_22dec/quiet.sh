#!/bin/bash
# quiet-machine benches (22 Dec): pause every `lhd train|eval` job (and Ray's workers), run the benches on main,
# resume the jobs
cd /work/main
. /work/main/docs/data/bench_22dec/pause.sh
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
