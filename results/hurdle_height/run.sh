#!/usr/bin/env bash
# The hurdle searched from the 0.9 m leap (results/score_success/search_0.9_success), success-scored,
# on the LiDAR's edge over random hurdle positions U(2, 3) m:
#   bash results/hurdle_height/run.sh steps     # the hurdle raised in steps: 0.05, 0.1, 0.15, 0.2 m
#   bash results/hurdle_height/run.sh control   # the same generations at the full 0.2 m
#   bash results/hurdle_height/run.sh climb     # the climbing hurdle program, success-scored (against
#                                               # results/frequency_range's search_hurdle, cleared-scored)
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=results/hurdle_height
START=results/score_success/search_0.9_success/best.json
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
COMMON="--course hurdle --gap-sizes 0.45 --gap-size 0.45 --frequency 1.5 6.0 --gap-start-range 2.0 3.0 \
    --lidar-edge $UNPERT --population 32 --starts 16 --init-std 0.1 --final-candidates 4 --fall-cost 0.1 \
    --score-success"
GENERATIONS=6
case "$1" in
steps)
    from=$START
    seed=60
    for h in 0.05 0.1 0.15 0.2; do
        python -m train.leap_search --start "$from" $COMMON --hurdle-height $h --generations $GENERATIONS \
            --seed $seed --out $OUT/steps_$h
        from=$OUT/steps_$h/best.json
        seed=$((seed + 1))
    done
    ;;
control)
    python -m train.leap_search --start $START $COMMON --generations $((4 * GENERATIONS)) --seed 60 \
        --out $OUT/control
    ;;
climb)  # as results/frequency_range/run.sh hurdle (init std 0.05, seed 45), but --score-success
    python -m train.leap_search --start results/frequency_range/eval_hurdle_wide.json --course hurdle \
        --gap-sizes 0.45 --gap-size 0.45 --fall-cost 0.1 --frequency 1.5 6.0 --gap-start-range 2.0 3.0 \
        --lidar-edge $UNPERT --population 32 --starts 16 --init-std 0.05 --final-candidates 4 \
        --generations 8 --seed ${SEED:-45} --score-success --out $OUT/climb${SEED:+_seed$SEED}
    ;;
*) echo "usage: $0 steps|control|climb" >&2; exit 2 ;;
esac
