#!/usr/bin/env bash
# The inputs of docs/experiments/2026-12-24-where-the-limit-is.md, each made unless it exists
# (every datagen resumes). Run from the repository root:
#   nice -n 10 bash experiments/limit_data.sh STAGE [STAGE ...]   (stages below, in order)
# val      the AV2 validation caches at sensor seeds 900 (= data/cache/val_av2_r_w2s), 901, 902
# val903   the same at seed 903
# own      a slice of v31's training mix (bench/mixes/build_full.sh's specs and seeds) and the
#          same worlds with new drive seeds (+5000)
# l2       the two Lanelet2 tuning drives of recipes/candidate.sh (seeds 5100, 5101) as a sample
#          cache, data/cache/tune_l2 (the command of docs/experiments/2026-12-20-faster-simulation-inference-knobs.md), for the per-frame benches
# l2logs   the three Lanelet2 judging drives of recipes/candidate.sh as scene logs under runs/p2/
# real     the real 7fab2350 sweeps as a scene log (runs/real/7fab2350.mcap) and the first 14 s of
#          the simulated drive along its trajectory at sensor seeds 900-902 (runs/p2/sim14_*)
# ceiling  the three AV2 drives at four other sensor seeds (910-913), data/cache/ceil_av2_w2s:
#          the fine-tuning data of the ceiling probe (never a model to ship)
# windows  the AV2 validation drives (seed 900) at LiDAR windows +-3, 4, 6 s
# sparse   the same at +-0 s (one sweep) and +-0.2 s (five sweeps): data/cache/val_av2_r_w{0,0.2}s
# w6s901   the same at +-6 s with sensor seed 901 (data/cache/val_av2_s901_w6s)
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
PY=${PY:-/work/main/.venv/bin/python}
AL="$PY -m autolabel.cli"
AV2=../shared/data/av2
LOGS=(7fab2350-7eaf-3b7e-a39d-6937a4c1bede 3bffdcff-c3a7-38b6-a0f2-64196d130958 3b3570b4-7b0b-3268-a571-b0889dbf40b6)
AVMAPS=$(for log in "${LOGS[@]}"; do echo --map "av2:$AV2/$log"; done)
F="--scenes 1 --seconds 30 --lidar av2"
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
# bench/mixes/build_full.sh's S and DRIVE, one job
S="--seconds 20 --lidar av2 --quiet --jobs 1 --window 2 --moving drop"
DRIVE="--terrain --road-relief 0.3 --speed 2:8 --stop-prob 0.8"
TUNE="--terrain --road-relief 0.3 --speed 2:8 --stop-prob 0.3"

sim() { local out=$1; shift; ls "$out"/*.mcap > /dev/null 2>&1 || $AL simulate "$@" -o "$out"; }
t() { echo "[$(date -u +%H:%M:%S)] $*"; }

for stage in "$@"; do
  case "$stage" in
    val|val903)
      seeds="900 901 902"; [ "$stage" = val903 ] && seeds=903
      for seed in $seeds; do
        cache=data/cache/val_av2_$([ $seed = 900 ] && echo r || echo s$seed)_w2s
        t "datagen $cache"
        # shellcheck disable=SC2086
        $AL datagen $AVMAPS $F --seed $seed --quiet --jobs 1 -o "$cache"
      done ;;
    own)
      # one or two drives of each style of the mix, with the seeds the mix was built with
      for off in 0 5000; do
        C=data/cache/own_$off
        t "datagen $C (drive seeds +$off)"
        $AL datagen --map procedural:0 --scenes 1 --seed $((100 + off)) $S -o $C
        $AL datagen --map $L2 --scenes 1 --seed $((300 + off)) --terrain $S -o $C
        $AL datagen --map procedural:48 --scenes 1 --seed $((100 + off)) --terrain --road-relief 0.3 $S -o $C
        # shellcheck disable=SC2086
        $AL datagen --map urban:100 --scenes 1 --seed $((600 + off)) $DRIVE $S -o $C
        # shellcheck disable=SC2086
        $AL datagen --map skewed:220 --scenes 1 --seed $((600 + off)) $DRIVE $S -o $C
        # shellcheck disable=SC2086
        $AL datagen --map wide:340 --scenes 1 --seed $((600 + off)) $DRIVE $S -o $C
      done ;;
    l2)
      t "datagen data/cache/tune_l2"
      # shellcheck disable=SC2086
      $AL datagen --map $L2 --scenes 2 --seed 5100 --seconds 30 --lidar av2 $TUNE --quiet --jobs 1 -o data/cache/tune_l2 ;;
    l2logs)
      # shellcheck disable=SC2086
      { sim runs/p2/tune_l2_5100 --map $L2 $F --seed 5100 $TUNE
        sim runs/p2/tune_l2_5101 --map $L2 $F --seed 5101 $TUNE
        sim runs/p2/l2_777 --map $L2 $F --seed 777; } ;;
    real)
      mkdir -p runs/real
      [ -f runs/real/7fab2350.mcap ] || $AL import av2 "$AV2/${LOGS[0]}" -o runs/real/7fab2350.mcap --quiet
      for seed in 900 901 902; do
        sim runs/p2/sim14_7fab2350_$seed --map "av2:$AV2/${LOGS[0]}" --scenes 1 --seconds 14 --lidar av2 --seed $seed --quiet
      done ;;
    ceiling)
      t "datagen data/cache/ceil_av2_w2s"
      # shellcheck disable=SC2086
      $AL datagen $AVMAPS --scenes 4 --seconds 30 --lidar av2 --seed 910 --quiet --jobs 1 -o data/cache/ceil_av2_w2s ;;
    windows)
      for w in 3 4 6; do
        t "datagen window $w"
        # shellcheck disable=SC2086
        $AL datagen $AVMAPS $F --seed 900 --window $w --quiet --jobs 1 -o data/cache/val_av2_r_w${w}s
      done ;;
    sparse)
      for w in 0 0.2; do
        t "datagen window $w"
        # shellcheck disable=SC2086
        $AL datagen $AVMAPS $F --seed 900 --window $w --quiet --jobs 1 -o data/cache/val_av2_r_w${w}s
      done ;;
    w6s901)
      t "datagen window 6, seed 901"
      # shellcheck disable=SC2086
      $AL datagen $AVMAPS $F --seed 901 --window 6 --quiet --jobs 1 -o data/cache/val_av2_s901_w6s ;;
    *) echo "unknown stage $stage" >&2; exit 2 ;;
  esac
done
t done
