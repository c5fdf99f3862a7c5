#!/usr/bin/env bash
# Inputs of docs/experiments/2026-12-24-real-traffic.md: the simulated drives with the road users
# of autolabel/sim/traffic.py, beside the same drives simulated before them (the caches and logs
# experiments/limit_data.sh built, symlinked into data/cache and runs/p2). One stage per input:
#
#   bash experiments/traffic_effect.sh sim14 | val | gen
#
#   sim14  the 14 s drive of 7fab2350 at sensor seeds 900-902 (autolabel simulate), for
#          experiments/real_vs_sim.py beside the real sweeps and runs/p2/sim14_7fab2350_*
#   val    the three AV2 validation drives at seed 900 (val_av2_r_w2s's command)
#   gen    the unseen drives of v31's training worlds (own_5000's commands)
#   means  the mean over the three sensor seeds of runs/real_vs_sim_traffic.log's rows (the
#          real log, then three old and three new simulated logs, each at three windows)
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH=$PWD OMP_NUM_THREADS=1
PY=${PY:-/work/main/.venv/bin/python}
AL="nice -n 10 $PY -m autolabel.cli"
AV2=../shared/data/av2
LOGS=(7fab2350-7eaf-3b7e-a39d-6937a4c1bede 3bffdcff-c3a7-38b6-a0f2-64196d130958 3b3570b4-7b0b-3268-a571-b0889dbf40b6)
AVMAPS=$(for log in "${LOGS[@]}"; do echo --map "av2:$AV2/$log"; done)
L2="lanelet2:../shared/data/lanelet2/mapping_example.osm"
S="--seconds 20 --lidar av2 --quiet --jobs 1 --window 2 --moving drop"
DRIVE="--terrain --road-relief 0.3 --speed 2:8 --stop-prob 0.8"
t() { echo "[$(date -u +%H:%M:%S)] $*"; }

for stage in "$@"; do
  case "$stage" in
    sim14)
      for seed in 900 901 902; do
        out=runs/traffic/sim14_7fab2350_$seed
        t "simulate $out"
        ls "$out"/*.mcap > /dev/null 2>&1 || $AL simulate --map "av2:$AV2/${LOGS[0]}" --scenes 1 \
          --seconds 14 --lidar av2 --seed $seed --quiet -o "$out"
      done ;;
    val)
      t "datagen data/cache/val_av2_traffic_w2s"
      $AL datagen $AVMAPS --scenes 1 --seconds 30 --lidar av2 --seed 900 --quiet --jobs 1 \
        -o data/cache/val_av2_traffic_w2s ;;
    gen)
      C=data/cache/own_5000_traffic
      t "datagen $C"
      $AL datagen --map procedural:0 --scenes 1 --seed 5100 $S -o $C
      $AL datagen --map $L2 --scenes 1 --seed 5300 --terrain $S -o $C
      $AL datagen --map procedural:48 --scenes 1 --seed 5100 --terrain --road-relief 0.3 $S -o $C
      $AL datagen --map urban:100 --scenes 1 --seed 5600 $DRIVE $S -o $C
      $AL datagen --map skewed:220 --scenes 1 --seed 5600 $DRIVE $S -o $C
      $AL datagen --map wide:340 --scenes 1 --seed 5600 $DRIVE $S -o $C ;;
    means)
      $PY - <<'PY'
import numpy as np
rows = [line.split() for line in open("runs/real_vs_sim_traffic.log") if ".mcap" in line]
groups = {}
for i, r in enumerate(rows):
    who = "real" if i < 3 else "old traffic" if i < 12 else "new traffic"
    groups.setdefault((who, r[1], r[2]), []).append((float(r[4]), float(r[10]), float(r[-1])))
for (who, w, n), v in groups.items():
    a = np.mean(v, axis=0)
    print(f"{who:<12} window {w:>5} s, {n:>2} sweeps, {len(v)} logs: mAP A {a[0]:.3f}, boundary {a[1]:.3f}, false curb {a[2]:.1f} m")
PY
      ;;
    *) echo "unknown stage $stage" >&2; exit 2 ;;
  esac
done
t done
