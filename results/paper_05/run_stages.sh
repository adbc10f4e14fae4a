#!/bin/bash
# The paper's three stages at the 0.5 m gap over a leap program with the attitude feedback
# (PROGRAM, by default results/landing_pitch/knees/best.json, searched on the LiDAR's edge, which
# it then reads in every stage), as
# results/paper_05_gx_more/run.sh runs them but with 80 iterations of stage 3, and the baseline: no
# mentor, the final task from the start, over the same program, at the stages' total env steps
# (24,576 + 491,520 + 983,040 = 122 iterations of 12,288). Each resumes where it stopped.
#   bash results/paper_05/run_stages.sh [stages|baseline]   (both by default, in turn; DIR and SEED
#   run them into another directory with another seed)
cd "$(dirname "$0")/../.."
export DIR=${DIR:-results/paper_05} GAP=0.5 PROGRAM=${PROGRAM:-results/landing_pitch/knees/best.json}
if [ "${1:-stages}" = stages ]; then
  STAGE3_ITERATIONS=80 bash results/paper_05_gx_more/run.sh 3 || exit 1
fi
if [ "${1:-baseline}" = baseline ]; then
  STAGE=baseline ITERATIONS=122 EXTRA="--ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 --ppo.policy-output-gain 0" \
    bash results/leap_prior/run.sh prior || exit 1
fi
exit 0
