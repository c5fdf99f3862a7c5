#!/usr/bin/env bash
# The figures a LiDAR model candidate is judged by (docs/MODEL.md, "How to reproduce it"), in
# one command: per frame and fused mAP on the tuning drives and the Lanelet2 drives (the
# choice), then the AV2 validation caches and the six AV2 drives as logs (looked at after).
# Missing inputs are made first, with the commands of docs/PIPELINE.md and docs/MODEL.md:
# the simulated logs under runs/p2/ (~10 min) and the AV2 validation caches over the current
# road surface (data/cache/val_av2_r_w2s and its seed-901 twin, ~5 min).
#
#   bash recipes/candidate.sh MODEL.pt [LOG_PREFIX [BASELINE_PREFIX]]
#     logs: runs/LOG_PREFIX_{tune,l2,acc_r,acc_pool,av2_logs}.log; with BASELINE_PREFIX (an
#     earlier run's prefix, e.g. v31_s21) also the four tuning and Lanelet2 changes against
#     it and their sum, the choice rule of docs/MODEL.md (a sum under ~0.04 is within what
#     two seeds of one recipe differ by)
#   FLAGS="--flip-tta" bash recipes/candidate.sh ...: inference flags for every figure (the
#     scene and per-frame benches take the same ones)
#
# About 6 min on the 2 cores once the inputs exist (v31, datagen beside it).
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL="${1:?usage: bash recipes/candidate.sh MODEL.pt [LOG_PREFIX]}"
[ -f "$MODEL" ] || { echo "no model file $MODEL" >&2; exit 2; }
PREFIX="${2:-$(basename "$(dirname "$MODEL")")}"
BASE="${3:-}"
if [ -n "$BASE" ] && [ ! -f "runs/${BASE}_tune.log" ]; then
  echo "no runs/${BASE}_tune.log: BASELINE_PREFIX names the logs of an earlier run" >&2; exit 2
fi
PY=".venv/bin/python"
AV2=../shared/data/av2
LOGS=(7fab2350-7eaf-3b7e-a39d-6937a4c1bede 3bffdcff-c3a7-38b6-a0f2-64196d130958 3b3570b4-7b0b-3268-a571-b0889dbf40b6)
[ -d "$AV2" ] || { echo "needs the AV2 logs of ../shared/data/av2" >&2; exit 2; }
# shellcheck source=recipes/tuning_drives.sh
source recipes/tuning_drives.sh
TUNE=$(tune_opts 0.3)
tuning_drives 0.3
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
sim runs/p2/tune_l2_5100 --map $L2 $F --seed 5100 $TUNE
sim runs/p2/tune_l2_5101 --map $L2 $F --seed 5101 $TUNE
sim runs/p2/l2_777 --map $L2 $F --seed 777
for log in "${LOGS[@]}"; do
  for seed in 900 901; do sim "runs/p2/sim_${log:0:8}_$seed" --map "av2:$AV2/$log" $F --seed $seed; done
done
for seed in 900 901; do
  cache=data/cache/val_av2_$([ $seed = 900 ] && echo r || echo s901)_w2s
  ls "$cache"/*.npz > /dev/null 2>&1 || $AL datagen $(for log in "${LOGS[@]}"; do echo --map "av2:$AV2/$log"; done) \
    $F --seed $seed --quiet --jobs 2 -o "$cache"
done

# shellcheck disable=SC2046  # four directories
$PY bench/scene_accuracy.py $(tuning_dirs) \
  --model "$MODEL" --threads 2 ${FLAGS:-} > "runs/${PREFIX}_tune.log"
$PY bench/scene_accuracy.py runs/p2/tune_l2_5100 runs/p2/tune_l2_5101 runs/p2/l2_777 \
  --model "$MODEL" --threads 2 ${FLAGS:-} > "runs/${PREFIX}_l2.log"
$PY bench/accuracy.py --model "$MODEL" --val data/cache/val_av2_r_w2s --val data/cache/val_av2_s901_w2s \
  --per-log --threads 2 --real-av2 /nonexistent ${FLAGS:-} > "runs/${PREFIX}_acc_pool.log"
$PY bench/accuracy.py --model "$MODEL" --val data/cache/val_av2_r_w2s \
  --per-log --threads 2 --real-av2 /nonexistent ${FLAGS:-} > "runs/${PREFIX}_acc_r.log"
$PY bench/scene_accuracy.py runs/p2/sim_{3b3570b4,3bffdcff,7fab2350}_{900,901} \
  --model "$MODEL" --threads 2 ${FLAGS:-} > "runs/${PREFIX}_av2_logs.log"

echo "model $MODEL (per frame / fused mAP A; choose on the first two, AV2 after)"
for part in tune l2 av2_logs; do
  read -r pf fu <<< "$(pair "runs/${PREFIX}_$part.log")"
  echo "  $part: $pf / $fu"
done
if [ -n "$BASE" ]; then
  read -r a b <<< "$(pair "runs/${PREFIX}_tune.log")"; read -r c d <<< "$(pair "runs/${PREFIX}_l2.log")"
  read -r A B <<< "$(pair "runs/${BASE}_tune.log")"; read -r C D <<< "$(pair "runs/${BASE}_l2.log")"
  awk -v a="$a" -v b="$b" -v c="$c" -v d="$d" -v A="$A" -v B="$B" -v C="$C" -v D="$D" -v base="$BASE" 'BEGIN {
    printf "  against %s: tuning %+.3f / %+.3f, Lanelet2 %+.3f / %+.3f, sum %+.3f\n",
      base, a - A, b - B, c - C, d - D, a - A + b - B + c - C + d - D }'
fi
for part in acc_r acc_pool; do
  echo "  $part: mAP A / B $(awk '$1 == "mAP" {print $2 " / " $3; exit}' "runs/${PREFIX}_$part.log")" \
    "($(grep -m1 'model / oracle' "runs/${PREFIX}_$part.log"))"
done
