#!/bin/bash
# quiet-machine benches (18 Dec, fifth sitting): pause every `lhd train|eval` job, run the benches on main and
# (for comparison) on the world of issue 13's table (a worktree of bea133e), resume the jobs
cd /work/main
PIDS=$(pgrep -f "lhd_taichi.cli (train|eval)" | tr '\n' ' ')
echo "pausing $PIDS"; kill -STOP $PIDS
trap "kill -CONT $PIDS; echo resumed" EXIT
export TI_OFFLINE_CACHE_FILE_PATH=/work/main/.cache/taichi MPLBACKEND=Agg
unset LHD_TI_THREADS OMP_NUM_THREADS
O=${OUT:-/work/main/docs/data/bench_18dec_fifth}; mkdir -p $O
OLD=/work/main-world13
B=/work/main/.venv/bin/lhd
old() { (cd $OLD && PYTHONPATH=$OLD /work/main/.venv/bin/python -m lhd_taichi.cli "$@"); }
sleep 20; uptime > $O/uptime0.txt
$B bench soil > $O/soil_train.json 2>/dev/null
$B bench soil --preset train_fast --no-compare > $O/soil_fast.json 2>/dev/null
old bench soil --preset train_fast --no-compare > $O/old_soil_fast.json 2>/dev/null
$B bench soil --preset train_fast --no-compare > $O/soil_fast2.json 2>/dev/null
$B bench env > $O/env.json 2>/dev/null
old bench env --modes single > $O/old_env_single.json 2>/dev/null
$B bench env --modes single > $O/env_single2.json 2>/dev/null
$B bench alc --alc configs/alc_tuned.yaml > $O/alc.json 2>/dev/null
for m in 350000:9 700000:18 350000:9; do
  $B bench soil --x-min 10 --pile-depth ${m#*:} --pile-mass ${m%:*} --no-compare >> $O/pile_mass.jsonl 2>/dev/null
done
uptime > $O/uptime1.txt
