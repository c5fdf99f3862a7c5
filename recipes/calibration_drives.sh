# Sourced (from the repository root): the simulated drives the confidence calibrator is fitted on
# (docs/CONFIDENCE.md), and the unseen drives it is judged on.
#
# Calibration drives: sixteen worlds of the generator's eight styles at map seeds 6000 and 6001
# (no training mix, tuning set or validation set uses them: training worlds are seeds 0-447,
# validation 1000-1003, tuning 5000 / 5100), drive seeds 800-807 and 810-817, 20 s each, with the
# tuning drives' options at road relief 0.3. Never the AV2 maps.
#
#   calibration_drives     simulates them into runs/cal/<style>/ and runs/cal/<style>_6001/
#                          (each unless a log is there)
#   calibration_dirs       prints those directories
#   unseen_drives          the tuning drives (recipes/tuning_drives.sh, relief 0.3) and the three
#                          AV2 maps simulated at seed 900 into runs/p2/sim_<log8>/
#   unseen_dirs            prints those directories
# shellcheck source=recipes/tuning_drives.sh
. recipes/tuning_drives.sh

# directory name, world, drive seed
CALIBRATION=(
  urban:urban:6000:800 skewed:skewed:6000:801 bikelane:bikelane:6000:802
  procedural:procedural:6000:803 wide:wide:6000:804 median:median:6000:805
  sheared:sheared:6000:806 unmarked:unmarked:6000:807
  urban_6001:urban:6001:810 skewed_6001:skewed:6001:811 bikelane_6001:bikelane:6001:812
  procedural_6001:procedural:6001:813 wide_6001:wide:6001:814 median_6001:median:6001:815
  sheared_6001:sheared:6001:816 unmarked_6001:unmarked:6001:817
)
AV2_LOGS=(7fab2350-7eaf-3b7e-a39d-6937a4c1bede 3bffdcff-c3a7-38b6-a0f2-64196d130958 3b3570b4-7b0b-3268-a571-b0889dbf40b6)

calibration_drives() {
  local drive name map world seed
  for drive in "${CALIBRATION[@]}"; do
    IFS=: read -r name map world seed <<< "$drive"
    # shellcheck disable=SC2046  # the options are words
    sim "runs/cal/$name" --map "$map:$world" --scenes 1 --seconds 20 --lidar av2 --seed "$seed" $(tune_opts 0.3)
  done
}

calibration_dirs() {
  local drive
  for drive in "${CALIBRATION[@]}"; do echo "runs/cal/${drive%%:*}"; done
}

unseen_drives() {
  local log
  tuning_drives 0.3
  for log in "${AV2_LOGS[@]}"; do
    sim "runs/p2/sim_${log:0:8}" --map "av2:../shared/data/av2/$log" $F --seed 900
  done
}

unseen_dirs() {
  local log
  tuning_dirs
  for log in "${AV2_LOGS[@]}"; do echo "runs/p2/sim_${log:0:8}"; done
}
