#!/usr/bin/env bash
# The long run: one schedule of 20,000 steps from the shipped model, on training worlds no model
# has seen, with a LiDAR window drawn per keyframe (docs/MODEL.md, "How to reproduce it").
#
#   bash recipes/long_run.sh [PART] [JOBS]
#     PART   N: only the first 1/N of every cache's worlds and drives (divides 12; default 1:
#            all), the same styles in the same shares; a later run with a smaller N completes
#            the caches (the shards already made are kept), as recipes/mixes/build_full.sh's
#     JOBS   scenes simulated at once (default 2, one per core)
#   STAGE=data | train | all (default all)   only build the caches, only train, or both
#   DRY=1   builds and trains nothing: one line per cache, the shards it holds against the
#           shards this PART makes
#   AL=CMD  the autolabel command (default .venv/bin/autolabel)
#
# Running it again after any stop resumes where it stopped: every datagen keeps the shards it
# made, and the training resumes from runs/long/last.pt (written every 100 steps) with the
# same schedule, EMA and batch order. A run resumed after a later pass completed the caches
# reads the larger mix from the step it had reached (runs/long/parts.log records, at every
# start of the training, the PART and the shards each cache held).
#
# Stage 1, the data: the 28 caches of recipes/mixes/full_w2ds_median.json folded into 14, one
# per style and repeat, with the same number of worlds per style, drive options and repeats
# (flat, terrain and relief procedural and Karlsruhe drives, urban, skewed, bike-lane, sheared,
# unmarked, wide and median worlds; 432 drives), at map seeds 2000 + the training mix's
# (2000-2447) and drive seeds 2000 + its (2100-2611): worlds and drives that no training mix
# (map seeds 0-447), validation (1000-1003), tuning (5000, Lanelet2 drives 5100-5101) or
# calibration set (6000) uses; the Karlsruhe map itself is the one file there is, driven at new
# seeds. Moving objects are dropped
# and each keyframe's window is drawn from 0-6 s (`datagen --window-range 0 6`: a quarter of the
# keyframes 1-5 sweeps, a quarter +-6 s, the rest log-uniform between): v31 saw only +-2 s and
# keeps 0.247 of its 0.499 on one sweep of the AV2 validation drives, while +-6 s lifts it to
# 0.528 without retraining (docs/experiments/2026-12-24-where-the-limit-is.md). The mix is
# written to recipes/mixes/long_r06.json (the caches under data/cache/long/).
#
# Stage 2, the training: `autolabel train --resume` from v31 (`--init
# autolabel/assets/polymap_default.pt`: fine-tuned on the validation geometry the same model
# reaches 0.906, so the capacity and the input hold the layouts; what it lacks is worlds, and
# a fresh start would spend the run relearning what v31 has), 20,000 steps, batch 4, 500 steps
# of warm-up then cosine decay to 0, a weight EMA of decay 0.999 (an average over the last
# ~1,000 steps: model.pt holds it), `--dilation 1` as every shipped model, a checkpoint every
# 100 steps, 2 threads. The peak rate is 1e-4: the highest of v31's fine-tunes, which lifted
# `val_av2_r_w2s` to 0.505-0.511 against 0.497 at 3e-5 in 2,500 steps
# (2026-12-22-decoder-depth.md) and moved the ceiling probe from 0.499 to 0.906 in 1,500
# without diverging (2026-12-24-where-the-limit-is.md). With the AV2 validation cache of the
# current simulator present (data/cache/eval_sim2/val_av2_r_w2s, made by recipes/report_table.sh;
# VAL=DIR names another)
# the run validates on it after every epoch and at its end (runs/long/log.jsonl). Its output:
# runs/long/train.out.
set -euo pipefail
cd "$(dirname "$0")/.."
PART="${1:-1}"
JOBS="${2:-2}"
STAGE="${STAGE:-all}"
AL="${AL:-.venv/bin/autolabel}"
case "$PART" in 1|2|3|4|6|12) ;; *) echo "PART must divide 12 (1, 2, 3, 4, 6, 12), got $PART" >&2; exit 2 ;; esac
case "$STAGE" in data|train|all) ;; *) echo "STAGE must be data, train or all, got $STAGE" >&2; exit 2 ;; esac
C=data/cache/long
MIX=recipes/mixes/long_r06.json
RUN=runs/long
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
TERRAIN="--terrain"
RELIEF="--terrain --road-relief 0.3"
DRIVE="--terrain --road-relief 0.3 --speed 2:8 --stop-prob 0.8"  # the generated streets' drives
# name  repeat  map (a seed range A-B, or Karlsruhe)  drives per map  drive seed  drive options
CACHES=(
  "flat_proc     1 procedural:2000-2011 1  2100"
  "flat_l2       1 L2                   12 2200"
  "terrain_proc  1 procedural:2000-2023 1  2100 TERRAIN"
  "terrain_l2    1 L2                   12 2300 TERRAIN"
  "relief_proc   1 procedural:2048-2071 1  2100 RELIEF"
  "relief_l2     1 L2                   12 2400 RELIEF"
  "urban         1 urban:2100-2219      1  2600 DRIVE"
  "skewed_x3     3 skewed:2220-2243     1  2600 DRIVE"
  "skewed        1 skewed:2256-2279     1  2600 DRIVE"
  "bikelane      2 bikelane:2256-2279   1  2600 DRIVE"
  "sheared       2 sheared:2280-2303    1  2600 DRIVE"
  "unmarked      2 unmarked:2304-2327   1  2600 DRIVE"
  "wide          2 wide:2340-2387       1  2600 DRIVE"
  "median        1 median:2400-2447     1  2600 DRIVE"
)
S="--seconds 20 --lidar av2 --window-range 0 6 --moving drop --quiet --jobs $JOBS"

# seed range A-B -> its first 1/PART; N drives -> N/PART
part_map() {
  if [ "$1" = L2 ]; then echo "$L2"; return; fi
  local kind=${1%%:*} range=${1#*:} lo hi
  lo=${range%-*}; hi=${range#*-}
  echo "$kind:$lo-$(( lo + (hi - lo + 1) / PART - 1 ))"
}
# the shards a cache holds (a drive with no usable keyframe leaves NAME.empty: done, no shard)
held() { (find -L "$1" -maxdepth 1 \( -name '*.npz' -o -name '*.empty' \) 2>/dev/null || true) | wc -l; }

data_stage() {
  local line name repeat map scenes seed opts want dir
  for line in "${CACHES[@]}"; do
    read -r name repeat map scenes seed opts <<< "$line"
    dir=$C/$name
    if [ "$map" = L2 ]; then scenes=$(( scenes / PART )); fi
    map=$(part_map "$map")
    if [ -n "${DRY:-}" ]; then
      if [[ $map =~ :([0-9]+)-([0-9]+)$ ]]; then
        want=$(( (BASH_REMATCH[2] - BASH_REMATCH[1] + 1) * scenes ))
      else
        want=$scenes
      fi
      printf '%-30s %3d / %3d%s\n' "$dir" "$(held "$dir")" "$want" \
        "$([ "$(held "$dir")" -ge "$want" ] && echo "" || echo "  (to do)")"
      continue
    fi
    # shellcheck disable=SC2086  # the options are words
    $AL datagen --map "$map" --scenes "$scenes" --seed "$seed" ${opts:+${!opts}} $S -o "$dir"
  done
}

write_mix() {
  local line name repeat first=1
  {
    echo '{"caches": ['
    for line in "${CACHES[@]}"; do
      read -r name repeat _ <<< "$line"
      [ $first = 1 ] || echo ","
      first=0
      if [ "$repeat" = 1 ]; then
        printf '  {"path": "../../%s/%s"}' "$C" "$name"
      else
        printf '  {"path": "../../%s/%s", "repeat": %d}' "$C" "$name" "$repeat"
      fi
    done
    printf '\n]}\n'
  } > "$MIX"
}

train_stage() {
  local val=() line name
  mkdir -p "$RUN"
  local cache=${VAL:-data/cache/eval_sim2/val_av2_r_w2s}
  [ -d "$cache" ] && val=(--val "$cache" --val-every 1)
  {
    printf '%s PART=%s' "$(date -u +%FT%TZ)" "$PART"
    for line in "${CACHES[@]}"; do
      read -r name _ <<< "$line"
      printf ' %s=%d' "$name" "$(held "$C/$name")"
    done
    echo
  } >> "$RUN/parts.log"
  $AL train --data "$MIX" --init autolabel/assets/polymap_default.pt --out "$RUN" --resume \
    --dilation 1 --epochs 1000 --max-steps 20000 --batch 4 --lr 1e-4 --warmup 500 \
    --schedule cosine --ema 0.999 --checkpoint-every 100 --threads 2 --no-progress --seed 38 \
    "${val[@]}" >> "$RUN/train.out" 2>&1
  tail -n 20 "$RUN/train.out"
}

[ -n "${DRY:-}" ] && { data_stage; exit 0; }
write_mix
if [ "$STAGE" != train ]; then data_stage; fi
if [ "$STAGE" != data ]; then train_stage; fi
