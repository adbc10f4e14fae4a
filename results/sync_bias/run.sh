#!/bin/bash
# The phase sync's bias (LeapFamily.sync_bias): the 0.9 m program of
# results/frequency_range/search_0.9_fifth evaluated at a few biases, and searched on at one, as
# results/frequency_range/run.sh gap_0.9_sixth searches it on at bias 0 (the control: same seed).
#   bash results/sync_bias/run.sh evaluate   # the program at bias 0, -0.3, -0.6 and +0.3 Hz
#   bash results/sync_bias/run.sh search     # searched on at bias -0.3 Hz
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=results/sync_bias
PROGRAM=results/frequency_range/search_0.9_fifth/best.json
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
EVAL="--gap-size 0.9 --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --evaluation-starts 100"
case "$1" in
evaluate)
    for bias in 0 -0.3 -0.6 0.3; do
        python -m train.leap_search --evaluate $PROGRAM $EVAL --sync-bias $bias --json $OUT/eval_fifth_bias$bias.json
    done
    ;;
search)
    python -m train.leap_search --start $PROGRAM --sync-bias -0.3 --gap-sizes 0.9 --gap-size 0.9 \
        --frequency 1.5 6.0 --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --population 32 --starts 16 \
        --init-std 0.05 --final-candidates 4 --generations 10 --seed 52 --out $OUT/search_0.9_bias
    ;;
*) echo "usage: $0 evaluate|search" >&2; exit 2 ;;
esac
