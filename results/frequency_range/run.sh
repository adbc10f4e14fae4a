#!/usr/bin/env bash
# Searches from the frequency-range evaluations' programs, in the wider range (1.5-6 Hz), on the
# LiDAR's edge over random gap starts U(2, 3) m:
#   bash results/frequency_range/run.sh gap_0.9   # the 0.9 m program, with every feedback term
#   bash results/frequency_range/run.sh gap_0.9_more   # its result, searched on
#   bash results/frequency_range/run.sh gap_0.9_again   # that result, searched on
#   bash results/frequency_range/run.sh gap_0.9_on   # and that one
#   bash results/frequency_range/run.sh gap_0.9_on_more   # gap_0.9_on's result, searched on
#   bash results/frequency_range/run.sh gap_0.9_on_noise   # the same, scored under action noise 0.01
#   bash results/frequency_range/run.sh gap_0.9_fifth   # gap_0.9_on_more's result, searched on
#   bash results/frequency_range/run.sh gap_0.9_sixth   # gap_0.9_fifth's result, searched on
#   bash results/frequency_range/run.sh gap_0.9_seventh # gap_0.9_sixth's result, searched on
#   bash results/frequency_range/run.sh hurdle    # the hurdle program
#   bash results/frequency_range/run.sh hurdle_from_0.9   # the hurdle from the 0.9 m program
set -euo pipefail
OUT=results/frequency_range
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
COMMON="--frequency 1.5 6.0 --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --population 32 --starts 16 \
    --init-std 0.05 --final-candidates 4"
ALL_TERMS=$(python -c "from agile_newton.leap_program import FEEDBACK_TERMS; print(' '.join(FEEDBACK_TERMS))")
case "$1" in
gap_0.9)
    python -m train.leap_search --start results/leap_gx_fb/search_0.9/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 12 --attitude-feedback --feedback-terms $ALL_TERMS --seed 44 --out $OUT/search_0.9
    ;;
gap_0.9_more)  # search_0.9 searched on
    python -m train.leap_search --start $OUT/search_0.9/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 8 --seed 46 --out $OUT/search_0.9_more
    ;;
gap_0.9_again)  # search_0.9_more searched on
    python -m train.leap_search --start $OUT/search_0.9_more/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 6 --seed 47 --out $OUT/search_0.9_again
    ;;
gap_0.9_on)  # search_0.9_again searched on
    python -m train.leap_search --start $OUT/search_0.9_again/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 10 --seed 48 --out $OUT/search_0.9_on
    ;;
gap_0.9_on_more)  # search_0.9_on searched on
    python -m train.leap_search --start $OUT/search_0.9_on/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 10 --seed 49 --out $OUT/search_0.9_on_more
    ;;
gap_0.9_on_noise)  # gap_0.9_on scored under a policy's exploration noise (std 0.01 on the action)
    python -m train.leap_search --start $OUT/search_0.9_again/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --action-noise 0.01 --generations 10 --seed 48 --out $OUT/search_0.9_on_noise
    ;;
gap_0.9_fifth)  # search_0.9_on_more searched on
    python -m train.leap_search --start $OUT/search_0.9_on_more/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 10 --seed 51 --out $OUT/search_0.9_fifth
    ;;
gap_0.9_sixth)  # search_0.9_fifth searched on
    python -m train.leap_search --start $OUT/search_0.9_fifth/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 10 --seed 52 --out $OUT/search_0.9_sixth
    ;;
gap_0.9_seventh)  # search_0.9_sixth searched on
    python -m train.leap_search --start $OUT/search_0.9_sixth/best.json --gap-sizes 0.9 --gap-size 0.9 \
        $COMMON --generations 10 --seed 54 --out $OUT/search_0.9_seventh
    ;;
hurdle_from_0.9)  # the hurdle searched from the 0.9 m program search_0.9_on, at a wider init std
    python -m train.leap_search --start $OUT/search_0.9_on/best.json --course hurdle \
        --gap-sizes 0.45 --gap-size 0.45 --fall-cost 0.1 $COMMON --init-std 0.2 --generations 12 --seed 50 \
        --out $OUT/search_hurdle_from_0.9
    ;;
hurdle)
    python -m train.leap_search --start results/hurdle_feedback_terms/more_continued/best.json --course hurdle \
        --gap-sizes 0.45 --gap-size 0.45 --fall-cost 0.1 $COMMON --generations 8 --seed 45 --out $OUT/search_hurdle
    ;;
*) echo "usage: $0 gap_0.9|gap_0.9_more|gap_0.9_again|gap_0.9_on|gap_0.9_on_more|gap_0.9_on_noise|gap_0.9_fifth|gap_0.9_sixth|gap_0.9_seventh|hurdle|hurdle_from_0.9" >&2; exit 2 ;;
esac
