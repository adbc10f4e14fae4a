#!/usr/bin/env bash
# The programs of results/frequency_range, and the 0.9 m stages' policies, under a policy's
# exploration noise (std 0.01 on the action; one run at 0.003), over the same 100 random gap starts
# as their noise-free evaluations beside them in results/frequency_range and results/paper_09_wide.
#   bash results/action_noise_figure/evaluate.sh
set -euo pipefail
OUT=results/action_noise_figure
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
EVAL="--gap-start-range 2.0 3.0 --lidar-edge $UNPERT --evaluation-starts 100"
python -m train.leap_search --evaluate results/frequency_range/eval_gap_0.5_wide.json --gap-size 0.5 $EVAL \
    --action-noise 0.01 --json $OUT/eval_gap_0.5_wide_noise.json
python -m train.leap_search --evaluate results/frequency_range/eval_hurdle_wide.json --course hurdle --gap-size 0.45 \
    $EVAL --action-noise 0.01 --json $OUT/eval_hurdle_wide_noise.json
for p in search_0.9 search_0.9_more search_0.9_again search_0.9_on search_0.9_on_more search_0.9_fifth search_0.9_on_noise; do
    python -m train.leap_search --evaluate results/frequency_range/$p/best.json --gap-size 0.9 $EVAL \
        --action-noise 0.01 --json $OUT/eval_${p}_noise.json
done
python -m train.leap_search --evaluate results/frequency_range/search_0.9_again/best.json --gap-size 0.9 $EVAL \
    --action-noise 0.003 --json $OUT/eval_search_0.9_again_noise_0.003.json
python -m train.eval --checkpoint results/paper_09_wide/stage_1/best.pt --stage 3 --gap-size 0.9 --episodes 100 \
    --action-noise 0.01 --json $OUT/eval_paper_09_wide_stage_1_on_stage_3_noise.json
python -m train.eval --checkpoint results/paper_09_wide --stage 3 --gap-size 0.9 --episodes 100 \
    --action-noise 0.01 --json $OUT/eval_paper_09_wide_stage_3_noise.json
python -m train.eval --checkpoint results/paper_09_on/stage_1/best.pt --stage 3 --gap-size 0.9 --episodes 100 \
    --action-noise 0.01 --json $OUT/eval_paper_09_on_stage_1_on_stage_3_noise.json
python -m train.eval --checkpoint results/paper_09_on_more/stage_1/best.pt --stage 3 --gap-size 0.9 --episodes 100 \
    --action-noise 0.01 --json $OUT/eval_paper_09_on_more_stage_1_on_stage_3_noise.json
