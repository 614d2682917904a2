#!/bin/bash
# the session's last quiet window: `lhd bench soil --repeat 5` (the median of five pushes) and `lhd bench env`
cd /work/main
. /work/main/docs/data/bench_22dec/pause.sh
O=${OUT:-/work/main/docs/data/bench_22dec}
sleep 10; uptime > $O/uptime_repeat.txt
/work/main/.venv/bin/lhd bench soil --repeat 5 > $O/soil_train_repeat5.json 2>/dev/null
uptime >> $O/uptime_repeat.txt
/work/main/.venv/bin/lhd bench env --modes single > $O/env_single_late.json 2>/dev/null
uptime >> $O/uptime_repeat.txt
