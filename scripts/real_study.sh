#!/usr/bin/env bash
# The real-data study: TUM's RGBD-SLAM estimates of the three freiburg2 pioneer sequences with their
# ground truth. Each sequence in turn is the test one; the network trains on the first 80% of the other
# two and validates on their last 20%. Results go to model/results/tum-rgbdslam/.
# Usage: bash scripts/real_study.sh TUM_FOLDER  (the folder with the *-rgbdslam.txt and *-groundtruth.txt files)
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # torch threads fight over 2 busy cores otherwise
tum=${1:?usage: bash scripts/real_study.sh TUM_FOLDER}
work=${WORK:-build/real}
out=model/results/tum-rgbdslam
args=()
for s in 360 slam slam2; do
  args+=(--tum "$tum/freiburg2_pioneer_$s-rgbdslam.txt" "$tum/rgbd_dataset_freiburg2_pioneer_$s-groundtruth.txt")
done
.venv/bin/slamscope dataset "${args[@]}" --out "$work/tum"
mkdir -p "$out"
for s in 360 slam slam2; do
  .venv/bin/slamscope experiment "$work/tum" --test "freiburg2_pioneer_$s-rgbdslam" --methods stacked,shallow \
    --encoding relative --stride 1 --minutes "${MINUTES:-1.5}" --seed 0 --out "$work/test-$s"
  cp "$work/test-$s/table3.md" "$out/test-$s-table3.md"
  cp "$work/test-$s/table3.csv" "$out/test-$s-table3.csv"
  cp "$work/test-$s/results.json" "$out/test-$s-results.json"
done
