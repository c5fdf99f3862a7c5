#!/usr/bin/env bash
# The ceiling on real geometry (issue 38 part 1; docs/experiments/2026-12-24-where-the-limit-is.md):
# the shipped model fine-tuned on the three AV2 validation drives simulated at four other sensor
# seeds (experiments/limit_data.sh ceiling), then scored on data/cache/val_av2_r_w2s (seed 900).
# The model has seen the validation geometry: it is a probe, never a model to ship.
#   nice -n 10 bash experiments/ceiling_finetune.sh [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
PY=${PY:-/work/main/.venv/bin/python}
STEPS=${1:-1500}
$PY -m autolabel.cli train --data data/cache/ceil_av2_w2s --init autolabel/assets/polymap_default.pt \
  --out runs/ceil_av2 --dilation 1 --epochs 1000 --max-steps "$STEPS" --batch 4 --lr 1e-4 --warmup 50 \
  --threads 1 --checkpoint-every 100 --no-progress --seed 38
$PY -u bench/accuracy.py --model runs/ceil_av2/model.pt --val data/cache/val_av2_r_w2s --per-log --threads 1 \
  --real-av2 /nonexistent
