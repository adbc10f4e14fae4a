#!/bin/bash
# The 0.9 m search scored on the task's success (train.leap_search --score-success) against the
# same search scored on the clear (results/frequency_range/run.sh gap_0.9_seventh, the control: the
# same start program, seed and generations); then, at the same env steps, twice the starts per
# program in half the generations.
#   bash results/score_success/run.sh success        # 10 generations of 32 programs x 16 starts
#   bash results/score_success/run.sh more_starts    # 5 generations of 32 programs x 32 starts
#   bash results/score_success/run.sh success_seed56 # success at a second seed, and its control:
#   bash results/score_success/run.sh clear_seed56   # the same search scored on the clear
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=results/score_success
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
BASE="--start results/frequency_range/search_0.9_sixth/best.json --gap-sizes 0.9 --gap-size 0.9 \
    --frequency 1.5 6.0 --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --population 32 --init-std 0.05 \
    --final-candidates 4"
COMMON="$BASE --score-success"
case "$1" in
success) python -m train.leap_search $COMMON --starts 16 --generations 10 --seed 54 --out $OUT/search_0.9_success ;;
more_starts) python -m train.leap_search $COMMON --starts 32 --generations 5 --seed 55 --out $OUT/search_0.9_more_starts ;;
success_seed56) python -m train.leap_search $COMMON --starts 16 --generations 10 --seed 56 --out $OUT/search_0.9_success_seed56 ;;
clear_seed56) python -m train.leap_search $BASE --starts 16 --generations 10 --seed 56 --out $OUT/search_0.9_clear_seed56 ;;
*) echo "usage: $0 success|more_starts|success_seed56|clear_seed56" >&2; exit 2 ;;
esac
