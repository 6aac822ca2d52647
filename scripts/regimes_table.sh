#!/usr/bin/env bash
# Issue 19 §4: is there a regime where a recurrent network beats least squares? Two of the simulator's
# error sources that a linear calibration of motions cannot model (slam.sim.odometry): turns
# over-counted in proportion to their rate (turn skid, non-linear) and slippery floor patches the
# odometry cannot see (stateful: where the robot is). Each on top of the paper preset's wheels, 36 new
# trajectories of 900 frames (seeds below, used nowhere else), the last 12 held out as the test set;
# the stacked LSTM in its stream form (on the calibration of its inputs, with the odometry) and in the
# paper's windowed form, each beside the calibration of the same inputs, by `slamscope experiment`
# (its paired.md: the network minus the calibration, per test trajectory, with a bootstrap interval).
# A smaller scale than issue 9's 72 x 1,500 frames, said in each table's command.txt: the 2-core
# machine's time.
#
# Usage: bash scripts/regimes_table.sh WORK_DIR [OUT_DIR]   (OUT_DIR default model/results)
# (WORK_DIR keeps the datasets: a second call trains on them again. An OUT_DIR/regime-* folder holds
# the command.txt this script adds (and regime.png, scripts/regime_figure.py), which `experiment` did
# not write, so it refuses to replace the folder:
# remove the folder to remake it.)
set -euo pipefail
WORK=${1:?usage: scripts/regimes_table.sh WORK_DIR [OUT_DIR]}
OUT=${2:-model/results}
SLAMSCOPE=${SLAMSCOPE:-slamscope}
COUNT=36 FRAMES=900 TEST=12
METHODS=calibration+odometry,stacked-calibrated+odometry:6,stacked:4

regime() {
    local name=$1 seed=$2
    shift 2
    local data="$WORK/$name"
    [ -e "$data/dataset.json" ] || "$SLAMSCOPE" dataset --preset paper --world paper-room --trajectory mixed \
        --count "$COUNT" --frames "$FRAMES" --seed "$seed" "$@" --out "$data"
    local tests
    tests=$(python3 -c "import json,sys; t=json.load(open(sys.argv[1]))['trajectories']; print(','.join(x['name'] for x in t[-int(sys.argv[2]):]))" "$data/dataset.json" "$TEST")
    OMP_NUM_THREADS=1 "$SLAMSCOPE" experiment "$data" --methods "$METHODS" --test "$tests" --patience 50 \
        --out "$OUT/regime-$name"
    {
        echo "$SLAMSCOPE dataset --preset paper --world paper-room --trajectory mixed --count $COUNT --frames $FRAMES --seed $seed $* --out $data"
        echo "OMP_NUM_THREADS=1 $SLAMSCOPE experiment $data --methods $METHODS --test <the last $TEST> --patience 50 --out $OUT/regime-$name"
        echo "# scripts/regimes_table.sh (issue 19 §4): $COUNT trajectories x $FRAMES frames, the last $TEST the test set; smaller than issue 9's scale"
    } > "$OUT/regime-$name/command.txt"
}

regime turn-skid 9000 --turn-skid 0.5
regime slip-patches 9100 --slip-patches 8 --slip 0.3
