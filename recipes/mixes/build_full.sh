#!/usr/bin/env bash
# Every training cache of polymap_v14's mix (g_mix5s, docs/experiments/2026-12-18-polymap-v14.md),
# with the flat replay worlds and the bike-lane / second skewed worlds
# (docs/experiments/2026-12-18-bike-lane-share.md), in one place, for the mix
# recipes/mixes/full.json (+-1 s LiDAR window, the caches under data/cache/) or full_w2.json
# (+-2 s, the default window, under data/cache/w2/). Each datagen resumes,
# so the script can be stopped and run again. Current code draws the GT right, so none of these
# need tools/relabel_cache.py (the g_* caches of the card were relabeled copies of older ones).
# datagen drops moving objects by default (BevConfig.drop_moving); the caches
# under data/cache/ and data/cache/w2/ keep them (built before that default), and a cache refuses to be
# resumed with the other setting, so MOVING=drop builds into data/cache/d/ or data/cache/w2d/
# (mix recipes/mixes/full_d.json or full_w2d.json). It also builds 24 worlds of
# the sheared style (crossings laid along the cross street, docs/MAPS.md) and 24 of the
# unmarked style (sheared, some lane lines unpainted), which only the mixes
# full_w2d_sheared.json (full_w2d + the sheared worlds) and full_w2d_unmarked.json (+ both) list.
# The BEV's road surface is a spline along the heading (bev.ROAD_SURFACE; the caches of the
# quadratic before it are under the names without "s"), and every directory name gains an
# "s": data/cache/w2ds/ for the +-2 s window with moving objects dropped (mix
# recipes/mixes/full_w2ds_wide.json: the whole mix with the wide worlds;
# full_w2ds_median.json: also the 48 median worlds).
#
#   bash recipes/mixes/build_full.sh [JOBS] [WINDOW] [PART] [MOVING]
#     JOBS    scenes at once (default 2, one per core)
#     WINDOW  LiDAR window in seconds, 1 or 2 (default 2)
#     PART    N: only the first 1/N of every cache's worlds and drives (default 1: all), a
#             smaller mix of the same styles in the same shares; a later run with a smaller N
#             completes the caches (the shards already made are kept)
#     MOVING  keep (default: the caches of polymap_v14's mix) or drop (the labeling default)
#   DRY=1 bash recipes/mixes/build_full.sh ...   builds nothing: one line per cache, with the
#     shards it holds (a drive with no usable keyframe counts, as its .empty marker) against
#     the shards these arguments build (what is left to do)
#
# 288 scenes (336 with the sheared and unmarked worlds), ~11,800 keyframes (~13,700): ~2.6 h with 2 jobs on the 2-core machine at +-1 s (flat_proc, the
# first cache, 492 kf, took 6 min 31 s there: 75 kf per minute,
# docs/experiments/2026-12-20-faster-simulation-inference-knobs.md). Then a fine-tune of polymap_v14 on it, with the
# flags of v20_m11 (docs/experiments/2026-12-18-averaging-fine-tunes.md), ~25 min per 2,500 steps on the 2 cores; polymap_v14 itself
# was two such passes (the second --init from the first's model.pt):
#   autolabel train --data recipes/mixes/full_w2.json --init autolabel/assets/polymap_default.pt \
#     --out runs/v22_full --dilation 1 --epochs 1000 --max-steps 2500 --batch 4 --lr 3e-5 \
#     --warmup 50 --threads 2 --checkpoint-every 100 --no-progress --seed 18
set -euo pipefail
cd "$(dirname "$0")/../.."
JOBS="${1:-2}"
WINDOW="${2:-2}"
PART="${3:-1}"
MOVING="${4:-keep}"
DG=".venv/bin/autolabel datagen"
# DRY=1: each datagen call below only reports its cache (shards there / shards it makes)
have_want() {
  local map="" scenes=1 out="" want have
  while [ $# -gt 0 ]; do
    case "$1" in
      --map) map=$2; shift 2 ;;
      --scenes) scenes=$2; shift 2 ;;
      -o) out=$2; shift 2 ;;
      *) shift ;;
    esac
  done
  if [[ $map =~ :([0-9]+)-([0-9]+)$ ]]; then
    want=$(( (BASH_REMATCH[2] - BASH_REMATCH[1] + 1) * scenes ))
  else
    want=$scenes
  fi
  # a drive with no usable keyframe leaves NAME.empty instead of NAME.npz: done, no shard
  have=$( (find "$out" -maxdepth 1 \( -name '*.npz' -o -name '*.empty' \) 2>/dev/null || true) | wc -l)
  printf '%-32s %3d / %3d%s\n' "$out" "$have" "$want" "$([ "$have" -ge "$want" ] && echo "" || echo "  (to do)")"
}
[ -n "${DRY:-}" ] && DG=have_want
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
case "$WINDOW" in
  1) C=data/cache ;;
  2) C=data/cache/w2 ;;
  *) echo "WINDOW must be 1 or 2, got $WINDOW" >&2; exit 2 ;;
esac
MIX=$([ "$WINDOW" = 1 ] && echo full || echo full_w2)
case "$MOVING" in
  keep) ;;
  drop) C=$([ "$WINDOW" = 1 ] && echo data/cache/d || echo data/cache/w2d); MIX=${MIX}d ;;
  *) echo "MOVING must be keep or drop, got $MOVING" >&2; exit 2 ;;
esac
# heights above the spline road surface (bev.ROAD_SURFACE): new directories,
# the caches above hold the quadratic's and datagen refuses to resume them
C=${C}s; MIX=${MIX}s
S="--seconds 20 --lidar av2 --quiet --jobs $JOBS --window $WINDOW --moving $MOVING"
case "$PART" in 1|2|3|4|6|12) ;; *) echo "PART must divide 12 (1, 2, 3, 4, 6, 12), got $PART" >&2; exit 2 ;; esac
# seed range A-B -> its first 1/PART; N scenes -> N/PART
r() { local lo=${1%-*} hi=${1#*-}; echo "$lo-$(( lo + (hi - lo + 1) / PART - 1 ))"; }
n() { echo $(( $1 / PART )); }
DRIVE="--seed 600 --terrain --road-relief 0.3 --speed 2:8 --stop-prob 0.8"

# flat: procedural 0-11 and 12 Karlsruhe drives (polymap_v2's `train` was 0-7 and 10 of them)
$DG --map procedural:$(r 0-11) --scenes 1 --seed 100 $S -o $C/flat_proc
$DG --map $L2 --scenes $(n 12) --seed 200 $S -o $C/flat_l2
# terrain beside the road
$DG --map procedural:$(r 0-23) --scenes 1 --seed 100 --terrain $S -o $C/terrain_proc
$DG --map $L2 --scenes $(n 12) --seed 300 --terrain $S -o $C/terrain_l2
# terrain and relief under the road
$DG --map procedural:$(r 48-71) --scenes 1 --seed 100 --terrain --road-relief 0.3 $S -o $C/relief_proc
$DG --map $L2 --scenes $(n 12) --seed 400 --terrain --road-relief 0.3 $S -o $C/relief_l2
# urban worlds, stop-and-go drives
for u in a:100-111 b:112-123 c:124-147 d:148-171 e:172-195 f:196-219; do
  $DG --map urban:$(r ${u#*:}) --scenes 1 $DRIVE $S -o $C/urban_${u%%:*}
done
# skewed junctions, bike lanes with split yellow centres
$DG --map skewed:$(r 220-231) --scenes 1 $DRIVE $S -o $C/skewed_a
$DG --map skewed:$(r 232-243) --scenes 1 $DRIVE $S -o $C/skewed_b
$DG --map skewed:$(r 256-267) --scenes 1 $DRIVE $S -o $C/skewed_256
$DG --map skewed:$(r 268-279) --scenes 1 $DRIVE $S -o $C/skewed_268
$DG --map bikelane:$(r 256-267) --scenes 1 $DRIVE $S -o $C/bikelane_a
$DG --map bikelane:$(r 268-279) --scenes 1 $DRIVE $S -o $C/bikelane_b
# skewed junctions with their crossings along the cross streets (docs/MAPS.md, sheared)
$DG --map sheared:$(r 280-291) --scenes 1 $DRIVE $S -o $C/sheared_280
$DG --map sheared:$(r 292-303) --scenes 1 $DRIVE $S -o $C/sheared_292
# the same with some lane lines and yellow centres unpainted (docs/MAPS.md, unmarked)
$DG --map unmarked:$(r 304-315) --scenes 1 $DRIVE $S -o $C/unmarked_304
$DG --map unmarked:$(r 316-327) --scenes 1 $DRIVE $S -o $C/unmarked_316
# the same with bike lanes, split yellow centres and wide one-lane streets (docs/MAPS.md, wide)
for w in 340 352 364 376; do
  $DG --map wide:$(r $w-$((w + 11))) --scenes 1 $DRIVE $S -o $C/wide_$w
done
# the same with split yellow centres made raised strips under their lines (docs/MAPS.md, median)
for m in 400 424; do
  $DG --map median:$(r $m-$((m + 23))) --scenes 1 $DRIVE $S -o $C/median_$m
done
[ -n "${DRY:-}" ] && exit 0
echo "caches ready for recipes/mixes/$MIX.json (and ${MIX}_sheared.json, ${MIX}_unmarked.json, ${MIX}_wide.json, ${MIX}_median.json where they exist)"
