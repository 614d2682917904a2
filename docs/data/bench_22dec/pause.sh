# sourced by quiet.sh and ab.sh: pause every `lhd train|eval` job (and Ray's workers) until the script exits
PIDS=$(pgrep -f "lhd_taichi.cli (train|eval)|ray::" | tr '\n' ' ')
echo "pausing $PIDS"; [ -n "$PIDS" ] && kill -STOP $PIDS
trap "[ -n \"$PIDS\" ] && kill -CONT $PIDS; echo resumed" EXIT
export TI_OFFLINE_CACHE_FILE_PATH=/work/main/.cache/taichi MPLBACKEND=Agg
unset LHD_TI_THREADS OMP_NUM_THREADS
