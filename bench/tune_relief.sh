#!/usr/bin/env bash
# The four tuning drives of bench/candidate.sh simulated again at other road reliefs (the same
# maps, seeds, speeds and stops; `--road-relief` 0.3 there) and a model judged on each set:
# how much rough roads cost a model on drives like its training (docs/MODEL.md "Session 26").
# ~80 s per drive to simulate, ~2 min per set to judge.
#
#   bash bench/tune_relief.sh [MODEL.pt [RELIEF ...]]
#     defaults: the shipped LiDAR model, reliefs 0.1 and 0.0; logs runs/p2/tune_*_reliefR/,
#     per frame and fused mAP in runs/NAME_tune_reliefR.log (NAME: the model file's stem)
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL="${1:-autolabel/assets/polymap_default.pt}"
[ -f "$MODEL" ] || { echo "no model file $MODEL" >&2; exit 2; }
shift || true
if [ $# -gt 0 ]; then RELIEFS=("$@"); else RELIEFS=(0.1 0.0); fi
NAME=$(basename "$MODEL" .pt)
AL=".venv/bin/autolabel"
for relief in "${RELIEFS[@]}"; do
  seed=700
  logs=()
  for map in urban skewed bikelane procedural; do
    out="runs/p2/tune_$([ $map = procedural ] && echo proc || echo $map)_relief$relief"
    ls "$out"/*.mcap > /dev/null 2>&1 || $AL simulate --map "$map:5000" --scenes 1 --seconds 30 \
      --lidar av2 --seed $seed --terrain --road-relief "$relief" --speed 2:8 --stop-prob 0.3 -o "$out"
    logs+=("$out")
    seed=$((seed + 1))
  done
  .venv/bin/python bench/scene_accuracy.py "${logs[@]}" --model "$MODEL" --threads 2 \
    > "runs/${NAME}_tune_relief$relief.log"
  echo "relief $relief: $(awk '$2 == "per" {p = $5} $2 == "fused" {f = $4} END {print p " / " f}' \
    "runs/${NAME}_tune_relief$relief.log") (per frame / fused mAP A)"
done
