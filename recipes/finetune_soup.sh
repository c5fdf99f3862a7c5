#!/usr/bin/env bash
# One fine-tune recipe of docs/MODEL.md ("How to reproduce it") run with two seeds, their soup,
# and all three judged: `autolabel train` with the card's flags from INIT on MIX (runs/NAME_a, runs/NAME_b), then
# recipes/soup.py (runs/NAME_soup.pt, equal weights), then recipes/candidate.sh on each, against
# the logs of BASELINE_PREFIX. Each training takes 20-35 min alone on the 2 cores (20 min 15 s
# for v35h_a on the half mix, 34 min for v33h; ~35 min on the whole rebuilt mix, read from
# disk: docs/experiments/2026-12-21-weight-average-half-mix.md, 2026-12-21-v31-half-mix.md,
# 2026-12-21-second-seed-half-mix.md) and 12-15 GB of memory, so they run one after the
# other (two side by side fill the machine). A stopped run resumes from its last checkpoint
# when the script is started again.
#
#   bash recipes/finetune_soup.sh MIX.json NAME SEED_A SEED_B [INIT] [BASELINE_PREFIX]
#     INIT defaults to the shipped LiDAR model, BASELINE_PREFIX to v31_s23;
#     STEPS=N (default 2500) and EVAL=0 (train and soup only) from the environment;
#     WISE=W (e.g. 0.25) also makes and judges runs/NAME_wise.pt: INIT at 1 - W with the soup
#     at W (recipes/soup.py, WiSE-FT; v31 + 0.25 of a narrow fine-tune held every figure that
#     the narrow fine-tune alone lost, docs/experiments/2026-12-21-weight-average-half-mix.md)
#
# The runs of docs/experiments/2026-12-22-next-steps.md, item 1: on the first half of
# data/cache/w2ds/ (docs/experiments/2026-12-21-second-seed-half-mix.md), then on all of it (check with DRY=1 bash recipes/mixes/build_full.sh 2 2 1 drop)
#   WISE=0.25 bash recipes/finetune_soup.sh recipes/mixes/half_w2ds_median.json v35h 35 37
#   WISE=0.25 bash recipes/finetune_soup.sh recipes/mixes/full_w2ds_median.json v35 35 37
set -euo pipefail
cd "$(dirname "$0")/.."
MIX="${1:?usage: bash recipes/finetune_soup.sh MIX.json NAME SEED_A SEED_B [INIT] [BASELINE_PREFIX]}"
NAME="${2:?NAME}"
SEED_A="${3:?SEED_A}"
SEED_B="${4:?SEED_B}"
INIT="${5:-autolabel/assets/polymap_default.pt}"
BASE="${6:-v31_s23}"
STEPS="${STEPS:-2500}"
[ -f "$MIX" ] || { echo "no mix file $MIX" >&2; exit 2; }
[ -f "$INIT" ] || { echo "no checkpoint $INIT" >&2; exit 2; }
for arm in a b; do
  seed=$([ $arm = a ] && echo "$SEED_A" || echo "$SEED_B")
  out="runs/${NAME}_$arm"
  if [ -f "$out/model.pt" ]; then echo "$out done"; continue; fi
  resume=$([ -f "$out/last.pt" ] && echo --resume || true)
  echo "train $out (seed $seed) $(date)"
  .venv/bin/autolabel train --data "$MIX" --init "$INIT" --out "$out" $resume --dilation 1 --epochs 1000 \
    --max-steps "$STEPS" --batch 4 --lr 3e-5 --warmup 50 --threads 2 --checkpoint-every 100 --no-progress \
    --seed "$seed" > "$out.log" 2>&1
done
.venv/bin/python recipes/soup.py "runs/${NAME}_soup.pt" "runs/${NAME}_a/model.pt" "runs/${NAME}_b/model.pt"
ARMS="a b soup"
if [ -n "${WISE:-}" ]; then
  .venv/bin/python recipes/soup.py "runs/${NAME}_wise.pt" "$INIT=$(awk "BEGIN { print 1 - $WISE }")" \
    "runs/${NAME}_soup.pt=$WISE"
  ARMS="$ARMS wise"
fi
echo "trained and souped $(date)"
[ "${EVAL:-1}" = 0 ] && exit 0
for m in $ARMS; do
  case $m in
    soup|wise) model="runs/${NAME}_$m.pt" ;;
    *) model="runs/${NAME}_$m/model.pt" ;;
  esac
  bash recipes/candidate.sh "$model" "${NAME}_$m" "$BASE"
done
