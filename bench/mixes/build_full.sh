#!/usr/bin/env bash
# Every training cache of polymap_v14's mix (g_mix5s, docs/MODEL.md), with the flat replay
# worlds and the bike-lane / second skewed worlds of sessions 9-10, in one place, for the mix
# bench/mixes/full.json. The caches go under data/cache/ (git-ignored); each datagen resumes,
# so the script can be stopped and run again. Current code draws the GT right, so none of these
# need tools/relabel_cache.py (the g_* caches of the card were relabeled copies of older ones).
#
#   bash bench/mixes/build_full.sh [JOBS]      # JOBS scenes at once (default 2, one per core)
#
# 288 scenes, ~11,800 keyframes: ~2.6 h with 2 jobs on the 2-core machine (flat_proc, the
# first cache, 492 kf, took 6 min 31 s there in session 14: 75 kf per minute). Then a fine-tune of polymap_v14 on it, with the
# flags of v20_m11 (docs/MODEL.md), ~25 min per 2,500 steps on the 2 cores; polymap_v14 itself
# was two such passes (the second --init from the first's model.pt):
#   autolabel train --data bench/mixes/full.json --init autolabel/assets/polymap_default.pt \
#     --out runs/v22_full --dilation 1 --epochs 1000 --max-steps 2500 --batch 4 --lr 3e-5 \
#     --warmup 50 --threads 2 --checkpoint-every 100 --no-progress --seed 18
set -euo pipefail
cd "$(dirname "$0")/../.."
JOBS="${1:-2}"
DG=".venv/bin/autolabel datagen"
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
C=data/cache
S="--seconds 20 --lidar av2 --quiet --jobs $JOBS"
DRIVE="--seed 600 --terrain --road-relief 0.3 --speed 2:8 --stop-prob 0.8"

# flat: procedural 0-11 and 12 Karlsruhe drives (polymap_v2's `train` was 0-7 and 10 of them)
$DG --map procedural:0-11 --scenes 1 --seed 100 $S -o $C/flat_proc
$DG --map $L2 --scenes 12 --seed 200 $S -o $C/flat_l2
# terrain beside the road
$DG --map procedural:0-23 --scenes 1 --seed 100 --terrain $S -o $C/terrain_proc
$DG --map $L2 --scenes 12 --seed 300 --terrain $S -o $C/terrain_l2
# terrain and relief under the road
$DG --map procedural:48-71 --scenes 1 --seed 100 --terrain --road-relief 0.3 $S -o $C/relief_proc
$DG --map $L2 --scenes 12 --seed 400 --terrain --road-relief 0.3 $S -o $C/relief_l2
# urban worlds, stop-and-go drives
for r in a:100-111 b:112-123 c:124-147 d:148-171 e:172-195 f:196-219; do
  $DG --map urban:${r#*:} --scenes 1 $DRIVE $S -o $C/urban_${r%%:*}
done
# skewed junctions, bike lanes with split yellow centres
$DG --map skewed:220-231 --scenes 1 $DRIVE $S -o $C/skewed_a
$DG --map skewed:232-243 --scenes 1 $DRIVE $S -o $C/skewed_b
$DG --map skewed:256-267 --scenes 1 $DRIVE $S -o $C/skewed_256
$DG --map skewed:268-279 --scenes 1 $DRIVE $S -o $C/skewed_268
$DG --map bikelane:256-267 --scenes 1 $DRIVE $S -o $C/bikelane_a
$DG --map bikelane:268-279 --scenes 1 $DRIVE $S -o $C/bikelane_b
echo "caches ready for bench/mixes/full.json"
