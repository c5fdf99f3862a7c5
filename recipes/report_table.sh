#!/usr/bin/env bash
# The report table of a LiDAR model (docs/MODEL.md, "Report table (current simulator)"): one
# markdown table of per frame and fused scene mAP@{0.5,1.0,1.5} and the AP per class on every
# evaluation set a model is judged on, built with this tree's simulator, plus the real sweeps
# beside the simulated ones and the inference time per tile.
#
#   bash recipes/report_table.sh MODEL.pt [PREFIX]
#     PREFIX   names the figures' logs, $E/PREFIX_*.log|json (default: the model's folder name)
#   STAGE=build | measure | all (default all)   only build the inputs, only measure what is
#            built (rows whose inputs are missing say so), or both
#   SIM=NAME the simulator version the inputs are built with and kept under (default sim2: the
#            simulator with Lanelet2 kerbs at the GT curbs and road users from the AV2 tracks):
#            E=runs/eval_NAME (drives, real log, figures) and C=data/cache/eval_NAME (caches)
#   PY=...   the Python (default .venv/bin/python); the code imported is this tree's
#
# Resumable: an input is built once and then marked by a SIMULATOR stamp file (the git commit
# and whether autolabel/ differed from it); a drive without the stamp is simulated again, a
# cache without it is resumed (datagen keeps its shards); a figure whose log exists is not
# measured again. Inputs, in the order they are built (docs/MODEL.md, "How to reproduce it"):
#   $E/tune_{proc,urban,skewed,bikelane}  the tuning drives (recipes/tuning_drives.sh, relief 0.3)
#   $E/tune_l2_5100, tune_l2_5101, l2_777 the Lanelet2 drives
#   $E/sim_<log8>_900, _901               the three AV2 logs driven at sensor seeds 900 and 901
#   $E/real/7fab2350.mcap                 the real sweeps of 7fab2350 (autolabel import av2)
#   $C/val_av2_r_w2s, val_av2_s901_w2s    the AV2 validation caches, seeds 900 and 901
# Unloaded: ~10 min the drives, ~5 min each cache, ~8 min the figures.
# shellcheck disable=SC2086,SC2119  # $F, $PY and the drive options are words; no suffix
set -euo pipefail
cd "$(dirname "$0")/.."
MODEL="${1:?usage: bash recipes/report_table.sh MODEL.pt [PREFIX]}"
[ -f "$MODEL" ] || { echo "no model file $MODEL" >&2; exit 2; }
PREFIX="${2:-$(basename "$(dirname "$(realpath "$MODEL")")")}"
STAGE="${STAGE:-all}"
case "$STAGE" in build|measure|all) ;; *) echo "STAGE must be build, measure or all, got $STAGE" >&2; exit 2 ;; esac
SIM="${SIM:-sim2}"
PY="${PY:-.venv/bin/python}"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
AL="$PY -m autolabel.cli"
E=runs/eval_$SIM
C=data/cache/eval_$SIM
AV2=../shared/data/av2
[ -d "$AV2" ] || { echo "needs the AV2 logs of $AV2" >&2; exit 2; }
LOGS=(7fab2350-7eaf-3b7e-a39d-6937a4c1bede 3bffdcff-c3a7-38b6-a0f2-64196d130958 3b3570b4-7b0b-3268-a571-b0889dbf40b6)
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
DRIVES=$E
# shellcheck source=recipes/tuning_drives.sh
source recipes/tuning_drives.sh
VAL=("$C/val_av2_r_w2s" "$C/val_av2_s901_w2s")
REAL=$E/real/7fab2350.mcap

built() { [ -f "$1/SIMULATOR" ]; }
stamp() {
  local dirty=""
  [ -z "$(git status --porcelain -- autolabel)" ] || dirty=" (autolabel/ differs from it)"
  echo "$(git rev-parse HEAD)$dirty $(date -u +%FT%TZ)" > "$1/SIMULATOR"
}
# tuning_drives.sh's sim, with the stamp: a drive that stopped half-way is simulated again
sim() {
  local out=$1; shift
  built "$out" && return 0
  rm -rf "$out"
  $AL simulate "$@" --quiet -o "$out" && stamp "$out"
}

build() {
  local log seed cache
  tuning_drives 0.3
  # shellcheck disable=SC2046  # the options are words
  sim "$E/tune_l2_5100" --map "$L2" $F --seed 5100 $(tune_opts 0.3)
  # shellcheck disable=SC2046
  sim "$E/tune_l2_5101" --map "$L2" $F --seed 5101 $(tune_opts 0.3)
  sim "$E/l2_777" --map "$L2" $F --seed 777
  for log in "${LOGS[@]}"; do
    for seed in 900 901; do sim "$E/sim_${log:0:8}_$seed" --map "av2:$AV2/$log" $F --seed $seed; done
  done
  if ! built "$E/real"; then
    mkdir -p "$E/real"
    $AL import av2 "$AV2/${LOGS[0]}" --quiet -o "$REAL" && stamp "$E/real"
  fi
  for seed in 900 901; do
    cache=${VAL[$([ $seed = 900 ] && echo 0 || echo 1)]}
    built "$cache" && continue
    # shellcheck disable=SC2046
    $AL datagen $(for log in "${LOGS[@]}"; do echo --map "av2:$AV2/$log"; done) \
      $F --seed $seed --quiet --jobs 2 -o "$cache" && stamp "$cache"
  done
}

# measure NAME INPUT... -- COMMAND...: COMMAND into $E/PREFIX_NAME.log unless it is there or an
# input is not built yet
measure() {
  local name=$1 dir; shift
  while [ "$1" != -- ]; do
    dir=$1; shift
    [ -f "$dir" ] && dir=$(dirname "$dir")
    built "$dir" || { echo "  $name: $dir not built yet" >&2; while [ "$1" != -- ]; do shift; done; return 0; }
  done
  shift
  [ -f "$E/${PREFIX}_$name.log" ] && return 0
  echo "  measuring $name" >&2
  "$@" > "$E/${PREFIX}_$name.tmp" && mv "$E/${PREFIX}_$name.tmp" "$E/${PREFIX}_$name.log"
}

scenes() {  # scenes NAME DIR...: bench/scene_accuracy.py over the drives, figures also as JSON
  local name=$1; shift
  measure "$name" "$@" -- $PY bench/scene_accuracy.py "$@" --model "$MODEL" --threads 2 \
    --json "$E/${PREFIX}_$name.json"
}

measure_all() {
  local av2_logs=() log seed
  mkdir -p "$E"
  for log in "${LOGS[@]}"; do for seed in 900 901; do av2_logs+=("$E/sim_${log:0:8}_$seed"); done; done
  # shellcheck disable=SC2046  # four directories
  scenes tune $(tuning_dirs)
  scenes l2 "$E/tune_l2_5100" "$E/tune_l2_5101" "$E/l2_777"
  scenes av2_logs "${av2_logs[@]}"
  measure acc_r "${VAL[0]}" -- $PY bench/accuracy.py --model "$MODEL" --val "${VAL[0]}" \
    --per-log --threads 2 --real-av2 /nonexistent --json "$E/${PREFIX}_acc_r.json"
  measure acc_pool "${VAL[@]}" -- $PY bench/accuracy.py --model "$MODEL" --val "${VAL[0]}" \
    --val "${VAL[1]}" --per-log --threads 2 --real-av2 /nonexistent --json "$E/${PREFIX}_acc_pool.json"
  # the real sweeps of 7fab2350 beside the simulated ones at the same pose: one sweep (the same
  # count on both sides), the window that holds both real sweeps (100.2 ms apart) and the
  # labeling window +-2 s (the real log has no more than those two sweeps to fill it)
  measure real "$REAL" "$E/sim_7fab2350_900" "$E/sim_7fab2350_901" -- \
    $PY experiments/real_vs_sim.py --real "$REAL" --sim "$E"/sim_7fab2350_900/*.mcap \
    --sim "$E"/sim_7fab2350_901/*.mcap --window 0 --window 0.15 --window 2 --model "$MODEL" \
    --threads 2
  measure infer "${VAL[0]}" -- $PY bench/infer_speed.py --model "$MODEL" --val "${VAL[0]}" \
    --threads 2 --batch 8
}

if [ "$STAGE" != measure ]; then build; fi
if [ "$STAGE" != build ]; then measure_all; fi
$PY recipes/report_table.py "$E" "$PREFIX" --model "$MODEL"
