#!/bin/bash
# quiet-machine benches: pause issue 13's jobs, run the benches, resume them
cd /work/main
PIDS=$(pgrep -f "lhd_taichi.cli (train|eval)" | tr '\n' ' ')
echo "pausing $PIDS"; kill -STOP $PIDS
trap "kill -CONT $PIDS; echo resumed" EXIT
export TI_OFFLINE_CACHE_FILE_PATH=/work/main/.cache/taichi MPLBACKEND=Agg
unset LHD_TI_THREADS OMP_NUM_THREADS
O=/tmp/probe/quiet; mkdir -p $O
sleep 20; uptime > $O/uptime0.txt
B=/work/main/.venv/bin/lhd
$B bench soil > $O/soil_train.json 2>/dev/null
$B bench soil --preset train_fast --no-compare > $O/soil_fast.json 2>/dev/null
(cd /work/exp && PYTHONPATH=/work/exp TI_OFFLINE_CACHE_FILE_PATH=/work/exp/.cache/taichi $B bench soil --preset train_fast --no-compare > $O/old_soil_fast.json 2>/dev/null)
$B bench soil --preset train_fast --no-compare > $O/soil_fast2.json 2>/dev/null
$B bench env > $O/env.json 2>/dev/null
(cd /work/exp && PYTHONPATH=/work/exp TI_OFFLINE_CACHE_FILE_PATH=/work/exp/.cache/taichi $B bench env --modes single > $O/old_env_single.json 2>/dev/null)
$B bench alc --alc configs/alc_tuned.yaml > $O/alc.json 2>/dev/null
for m in 350000:9 700000:18 350000:9; do
  $B bench soil --x-min 10 --pile-depth ${m#*:} --pile-mass ${m%:*} --no-compare >> $O/pile_mass.jsonl 2>/dev/null
done
uptime > $O/uptime1.txt
