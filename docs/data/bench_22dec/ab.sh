#!/bin/bash
# the same quiet window: main (this session's code) against the code before it (a worktree of 981752a at $OLD),
# alternated; issue 13's jobs paused
cd /work/main
. /work/main/docs/data/bench_22dec/pause.sh
O=${OUT:-/work/main/docs/data/bench_22dec}; OLD=${OLD:-/work/exp}
old() { (cd $OLD && PYTHONPATH=$OLD /work/main/.venv/bin/python -m lhd_taichi.cli "$@"); }
new() { /work/main/.venv/bin/lhd "$@"; }
sleep 10
for r in 1 2; do
  for v in old new; do
    uptime | sed "s/^/$v $r /" >> $O/ab_uptime.txt
    $v bench env --modes single 2>/dev/null | grep '^{' | sed "s/^/$v /" >> $O/ab_env_single.jsonl
    $v bench soil --preset train_fast --no-compare 2>/dev/null | grep '^{' | sed "s/^/$v /" >> $O/ab_soil_fast.jsonl
  done
done
