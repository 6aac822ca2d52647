#!/usr/bin/env bash
# Makes model/shipped/paper-room-turn-skid from scratch: the paper's windowed stacked LSTM (poses
# only) for one robot of issue 19 §4, the paper preset's wheels with turns over-counted in proportion
# to their rate (--turn-skid 0.5, a non-linear error that a linear calibration of the motions cannot
# take out). Its dataset is model/data/turn-skid-v1 (remade here only if absent): 72 paper-room drives
# of 1,000 frames, seeds 9200-9271; the last 24 (9248-9271) are its test drives, the other 48 train
# on their first 80 % and validate on their last 20 %.
#
# It trains in two stages, as it was made on the 2-core CPU machine (no GPU lent): 145 epochs
# (seed 0; the first run's 60-minute budget ended there, its best epoch the 144th), then fine-tuned
# from that checkpoint (seed 1, Adam's moments afresh) for STAGE2_EPOCHS more. The epoch counts are
# the runs', so that no wall-clock budget decides what is made. Early stopping (patience 50) keeps
# each stage's best epoch. About 25 s an epoch on one thread of this CPU.
# Usage: bash scripts/train_turn_skid.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}  # torch threads fight over 2 busy cores otherwise
bash scripts/setup.sh
work=${WORK:-build/turn-skid}
mkdir -p "$work"
STAGE2_EPOCHS=${STAGE2_EPOCHS:-181}  # the run: 181 epochs, its best the 179th (still falling)

data=model/data/turn-skid-v1
[ -f "$data/dataset.json" ] || .venv/bin/slamscope dataset --preset paper --world paper-room --trajectory mixed \
  --count 72 --frames 1000 --seed 9200 --workers 2 --turn-skid 0.5 --out "$data"
test=$(.venv/bin/python -c "import json, sys; t = json.load(open(sys.argv[1]))['trajectories']; \
print(','.join(x['name'] for x in t[-24:]))" "$data/dataset.json")

.venv/bin/slamscope experiment "$data" --out "$work/stage1" --methods stacked --epochs 145 --patience 50 \
  --stride 5 --seed 0 --test "$test"
.venv/bin/slamscope experiment "$data" --out "$work/stage2" --methods stacked --epochs "$STAGE2_EPOCHS" \
  --patience 50 --stride 5 --seed 1 --init "$work/stage1/stacked.pt" --test "$test"
.venv/bin/python scripts/ship_model.py "$work/stage2" "$data" paper-room-turn-skid stacked \
  --made-by "bash scripts/train_turn_skid.sh" --caveat "$(cat model/results/paper-room-turn-skid/caveat.txt)"
