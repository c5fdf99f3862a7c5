#!/usr/bin/env bash
# The four tuning drives of recipes/candidate.sh (recipes/tuning_drives.sh) simulated again at
# other road reliefs (the same maps, seeds, speeds and stops; `--road-relief` 0.3 there) and a
# model judged on each set: how much rough roads cost a model on drives like its training
# (docs/experiments/2026-12-22-whole-rebuilt-mix.md).
# ~80 s per drive to simulate, ~2 min per set to judge.
#
#   bash recipes/tune_relief.sh [MODEL.pt [RELIEF ...]]
#     defaults: the shipped LiDAR model, reliefs 0.1 and 0.0; logs runs/p2/tune_*_reliefR/,
#     per frame and fused mAP in runs/NAME_tune_reliefR.log (NAME: the model file's stem)
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL="${1:-autolabel/assets/polymap_default.pt}"
[ -f "$MODEL" ] || { echo "no model file $MODEL" >&2; exit 2; }
shift || true
if [ $# -gt 0 ]; then RELIEFS=("$@"); else RELIEFS=(0.1 0.0); fi
NAME=$(basename "$MODEL" .pt)
# shellcheck source=recipes/tuning_drives.sh
source recipes/tuning_drives.sh
for relief in "${RELIEFS[@]}"; do
  tuning_drives "$relief" "_relief$relief"
  # shellcheck disable=SC2046  # four directories
  .venv/bin/python bench/scene_accuracy.py $(tuning_dirs "_relief$relief") --model "$MODEL" --threads 2 \
    > "runs/${NAME}_tune_relief$relief.log"
  read -r pf fu <<< "$(pair "runs/${NAME}_tune_relief$relief.log")"
  echo "relief $relief: $pf / $fu (per frame / fused mAP A)"
done
