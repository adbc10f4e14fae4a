#!/usr/bin/env bash
# Each program over 100 random gap starts U(2, 3) m, in the PMTG frequency range it was searched in
# and in a wider one (FREQ, default 1.5-6 Hz; the program keeps its hertz), near edge from the LiDAR.
set -euo pipefail
FREQ=${FREQ:-"1.5 6.0"}
TAG=${TAG:-wide}
OUT=results/frequency_range
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
run() {  # name program course gap
    local name=$1 program=$2 course=$3 gap=$4
    common="--evaluate $program --course $course --gap-size $gap --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --evaluation-starts 100"
    [ -f $OUT/eval_${name}_control.json ] || python -m train.leap_search $common --json $OUT/eval_${name}_control.json
    python -m train.leap_search $common --frequency $FREQ --json $OUT/eval_${name}_$TAG.json
}
run gap_0.9 results/leap_gx_fb/search_0.9/best.json gap 0.9
run gap_0.5 results/landing_pitch/knees/best.json gap 0.5
run hurdle results/hurdle_feedback_terms/more_continued/best.json hurdle 0.45
