#!/bin/bash
# The 2x2 of A's shortfall: {B's MA L425, A's MA L350} x {random targets, A's MPA L350} on the 40 validation loadings.
cd /work/main-world13
export LHD_TI_THREADS=1 OMP_NUM_THREADS=1 MPLBACKEND=Agg TI_OFFLINE_CACHE_FILE_PATH=/work/main/.cache/taichi
PY=/work/main/.venv/bin/python
$PY -m lhd_taichi.cli eval configs/eval.yaml --ma sac:runs/repro_A/snapshots/ma_policy_L350.pt --positions random \
  --loadings 40 --seed 777 --no-progress --out runs/val40/A_L350_MA_random
$PY -m lhd_taichi.cli eval configs/eval.yaml --ma sac:runs/repro_B/snapshots/ma_policy_L425.pt \
  --positions mpa:runs/repro_A/snapshots/mpa_policy_L350.pt --loadings 40 --seed 777 --no-progress --out runs/val40/B_L425_MPA_A350
