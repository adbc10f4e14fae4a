#!/bin/bash
# The paper's three stages at the 0.5 m gap over a leap program with the attitude feedback
# (PROGRAM, by default results/landing_pitch/knees/best.json, searched on the LiDAR's edge, which
# it then reads in every stage), as
# results/paper_05_gx_more/run.sh runs them but with 80 iterations of stage 3, and the baseline: no
# mentor, the final task from the start, over the same program, at the stages' total env steps
# (24,576 + 491,520 + 983,040 = 122 iterations of 12,288). A finished stage says so in one line.
#   bash results/paper_05/run_stages.sh [stages|baseline]   (both by default, in turn; DIR and SEED
#   run them into another directory with another seed; EXTRA=--resume continues an interrupted one)
set -e
cd "$(dirname "$0")/../.."
export DIR=${DIR:-results/paper_05} GAP=0.5 PROGRAM=${PROGRAM:-results/landing_pitch/knees/best.json}
if [ "${1:-stages}" = stages ]; then
  STAGE3_ITERATIONS=80 bash results/paper_05_gx_more/run.sh 3
fi
if [ "${1:-baseline}" = baseline ]; then
  python -m train.stage --stage baseline --iterations 122 --num-envs 512 --population 4 --eval-envs-per-member 16 \
    --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 \
    --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 \
    --ppo.policy-output-gain 0 --seed ${SEED:-0} --leap-program $PROGRAM --gap-size $GAP --run-dir $DIR ${EXTRA:-}
fi
