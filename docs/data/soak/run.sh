#!/usr/bin/env bash
# issue 10's soak, pile by pile (resumable by pile): lhd bench alc --piles 4 --loadings 50, split with --first-pile
cd "$(dirname "$0")/../../.."  # the repository root
mkdir -p "${OUT:-runs/soak}"
export TI_OFFLINE_CACHE_FILE_PATH=$PWD/.cache/taichi MPLBACKEND=Agg LHD_TI_THREADS=1 OMP_NUM_THREADS=1
for p in 0 1 2 3; do
  [ -s ${OUT:-runs/soak}/pile$p.json ] && continue
  .venv/bin/lhd bench alc --piles 1 --first-pile $p --loadings 50 --out ${OUT:-runs/soak}/pile$p.jsonl 2> ${OUT:-runs/soak}/pile$p.err | grep -v '^\[Taichi\]' > ${OUT:-runs/soak}/pile$p.tmp  # Taichi's banner goes to stdout
  [ ${PIPESTATUS[0]} -eq 0 ] && mv ${OUT:-runs/soak}/pile$p.tmp ${OUT:-runs/soak}/pile$p.json
done
