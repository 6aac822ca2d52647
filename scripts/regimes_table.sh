#!/usr/bin/env bash
# Issue 19 §4: is there a regime where a recurrent network beats least squares? Two of the simulator's
# error sources that a linear calibration of motions cannot model (slam.sim.odometry): turns
# over-counted in proportion to their rate (turn skid, non-linear) and slippery floor patches the
# odometry cannot see (stateful: where the robot is). Each on top of the paper preset's wheels, new
# trajectories (seeds below, used nowhere else), the last third held out as the test set;
# the stacked LSTM in its stream form (on the calibration of its inputs, with the odometry) and in the
# paper's windowed form, each beside the calibration of the same inputs, by `slamscope experiment`
# (its paired.md: the network minus the calibration, per test trajectory, with a bootstrap interval).
# Two scales: the default, 36 trajectories of 900 frames (seeds 9000 and 9100), the last 12 held out; and
# SCALE=issue9, issue 9's (at least 72 trajectories of 1,000-3,000 poses): 72 of 1,000 frames (seeds 9200
# and 9300), the last 24 held out, the windowed form trained on every 5th window (the 2-core machine's time:
# a windowed epoch over all 48,000 training windows takes ~5 minutes on one thread), into regime-NAME-72/.
# REGIMES="turn-skid" makes one of the two (two calls side by side use both cores: WORKERS=1 each).
#
# Usage: [SCALE=issue9] [REGIMES=...] [WORKERS=N] bash scripts/regimes_table.sh WORK_DIR [OUT_DIR]   (OUT_DIR default model/results)
# (WORK_DIR keeps the datasets: a second call trains on them again. An OUT_DIR/regime-* folder holds
# the command.txt this script adds (and regime.png, scripts/regime_figure.py), which `experiment` did
# not write, so it refuses to replace the folder:
# remove the folder to remake it. The networks' checkpoints and per-trajectory plots it writes are not
# committed in model/results.)
set -euo pipefail
WORK=${1:?usage: scripts/regimes_table.sh WORK_DIR [OUT_DIR]}
OUT=${2:-model/results}
SLAMSCOPE=${SLAMSCOPE:-slamscope}
REGIMES=${REGIMES:-turn-skid slip-patches}
WORKERS=${WORKERS:-2}
if [ "${SCALE:-}" = issue9 ]; then
    COUNT=72 FRAMES=1000 TEST=24 STRIDE=5 SUFFIX=-72 SEEDS=(9200 9300)
    METHODS=calibration+odometry,stacked-calibrated+odometry:15,stacked:15
    SCALE_NOTE="issue 9's scale (72 trajectories of 1,000 poses), the windowed form on every 5th training window"
else
    COUNT=36 FRAMES=900 TEST=12 STRIDE=1 SUFFIX= SEEDS=(9000 9100)
    METHODS=calibration+odometry,stacked-calibrated+odometry:6,stacked:4
    SCALE_NOTE="smaller than issue 9's scale"
fi

declare -A FLAGS=([turn-skid]="--turn-skid 0.5" [slip-patches]="--slip-patches 8 --slip 0.3")
declare -A SEED_OF=([turn-skid]=${SEEDS[0]} [slip-patches]=${SEEDS[1]})
for name in $REGIMES; do  # every name checked before the first hour of work
    [ -n "${FLAGS[$name]:-}" ] || { echo "scripts/regimes_table.sh: REGIMES: unknown regime '$name' (turn-skid, slip-patches)" >&2; exit 2; }
done

regime() {
    local name=$1 seed=${SEED_OF[$1]} data="$WORK/$1" out="$OUT/regime-$1$SUFFIX"
    local flags
    read -ra flags <<< "${FLAGS[$name]}"
    local dataset=("$SLAMSCOPE" dataset --preset paper --world paper-room --trajectory mixed --count "$COUNT"
                   --frames "$FRAMES" --seed "$seed" --workers "$WORKERS" "${flags[@]}" --out "$data")
    [ -e "$data/dataset.json" ] || "${dataset[@]}"
    local tests
    tests=$(python3 -c "import json,sys; t=json.load(open(sys.argv[1]))['trajectories']; print(','.join(x['name'] for x in t[-int(sys.argv[2]):]))" "$data/dataset.json" "$TEST")
    local experiment=(experiment "$data" --methods "$METHODS" --patience 50 --stride "$STRIDE" --out "$out")
    OMP_NUM_THREADS=1 "$SLAMSCOPE" "${experiment[@]}" --test "$tests"
    {
        echo "${dataset[*]}"
        echo "OMP_NUM_THREADS=1 $SLAMSCOPE ${experiment[*]} --test <the last $TEST>"
        echo "# scripts/regimes_table.sh (issue 19 §4): $COUNT trajectories x $FRAMES frames, the last $TEST the test set; $SCALE_NOTE"
    } > "$out/command.txt"
}

for name in $REGIMES; do
    regime "$name"
done
