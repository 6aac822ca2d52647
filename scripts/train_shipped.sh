#!/usr/bin/env bash
# Makes the shipped models in model/shipped/ from scratch (datasets, seeds and budgets as recorded
# in each model's .json). Needs the TUM ground truths for the pioneer world: pass their folder.
# Usage: bash scripts/train_shipped.sh [TUM_GROUND_TRUTH_FOLDER]
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # torch threads fight over 2 busy cores otherwise
bash scripts/setup.sh
tum=${1:?usage: bash scripts/train_shipped.sh TUM_GROUND_TRUTH_FOLDER}
work=${WORK:-build/shipped}
mkdir -p "$work"

# paper-room: 16 trajectories (loop and random in turn), 1500 frames, seeds 100-115, stronger drift.
[ -f "$work/paper-room/dataset.json" ] || .venv/bin/slamscope dataset --world paper-room --trajectory mixed \
  --count 16 --frames 1500 --seed 100 --wheelbase-error 0.05 --wheel-radius-error 0.02 --out "$work/paper-room"
.venv/bin/slamscope experiment "$work/paper-room" --out "$work/paper-room-experiment" --stride 2 --minutes 3 --seed 0
.venv/bin/python scripts/ship_model.py "$work/paper-room-experiment" model/data/paper-room-v1 paper-room

# pioneer: worlds generated around the three freiburg2 pioneer paths, 2 seeds each.
[ -f "$work/pioneer/dataset.json" ] || .venv/bin/slamscope dataset --world around --count 6 --frames 1500 --seed 200 \
  --wheelbase-error 0.05 --wheel-radius-error 0.02 \
  --trajectory-from "$tum/rgbd_dataset_freiburg2_pioneer_360-groundtruth.txt" \
  --trajectory-from "$tum/rgbd_dataset_freiburg2_pioneer_slam-groundtruth.txt" \
  --trajectory-from "$tum/rgbd_dataset_freiburg2_pioneer_slam2-groundtruth.txt" --out "$work/pioneer"
.venv/bin/slamscope experiment "$work/pioneer" --out "$work/pioneer-experiment" --methods stacked --encoding relative \
  --stride 2 --minutes 4 --seed 0
.venv/bin/python scripts/ship_model.py "$work/pioneer-experiment" "$work/pioneer" pioneer
