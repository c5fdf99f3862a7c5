# Sourced by recipes/candidate.sh, tune_relief.sh and report_table.sh (run from the repository root): the one
# definition of the tuning drives a LiDAR model is chosen on (docs/MODEL.md, "How to reproduce
# it"; docs/experiments/2026-12-21-whole-mix-moving-dropped.md) and of how their figures are read back.
#
#   tuning_drives RELIEF [SUFFIX] simulates the four tuning drives (urban, skewed, bikelane and
#                                 procedural worlds, map seed 5000, drive seeds 700-703) at road
#                                 relief RELIEF into $DRIVES/tune_{proc,urban,skewed,bikelane}SUFFIX/,
#                                 each unless a log is there (DRIVES: runs/p2 unless set before
#                                 sourcing; recipes/report_table.sh sets its versioned folder)
#   tuning_dirs [SUFFIX]          prints those four directories, in the order the logs are judged
#   tune_opts RELIEF              the drive options of the tuning drives at that relief
#                                 (candidate.sh's are at 0.3, the Lanelet2 tuning drives' too)
#   sim OUT_DIR ARGS...           `autolabel simulate ARGS -o OUT_DIR`, unless a log is there
#   pair LOG                      "per-frame fused" mAP A of a bench/scene_accuracy.py log
AL="${AL:-.venv/bin/autolabel}"
DRIVES="${DRIVES:-runs/p2}"
F="--scenes 1 --seconds 30 --lidar av2"

tune_opts() {
  echo "--terrain --road-relief ${1:?tune_opts RELIEF} --speed 2:8 --stop-prob 0.3"
}

sim() {
  local out=$1; shift
  ls "$out"/*.mcap > /dev/null 2>&1 || $AL simulate "$@" -o "$out"
}

# the four tuning drives in the order they are judged: directory name, world, drive seed
TUNING=(proc:procedural:703 urban:urban:700 skewed:skewed:701 bikelane:bikelane:702)

tuning_drives() {
  local relief=${1:?tuning_drives RELIEF SUFFIX} suffix=${2-} drive name map seed
  for drive in "${TUNING[@]}"; do
    IFS=: read -r name map seed <<< "$drive"
    # shellcheck disable=SC2046  # the options are words
    sim "$DRIVES/tune_$name$suffix" --map "$map:5000" $F --seed "$seed" $(tune_opts "$relief")
  done
}

tuning_dirs() {
  local drive
  for drive in "${TUNING[@]}"; do echo "$DRIVES/tune_${drive%%:*}${1-}"; done
}

pair() {
  awk '$2 == "per" && $3 == "frame" {p = $5} $2 == "fused" {f = $4} END {print p, f}' "$1"
}
