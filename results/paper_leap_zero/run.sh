#!/bin/bash
# The paper's stages 2 and 3 at the 0.9 m gap from the 0.9 m stage-1 policy (results/leap_zero,
# copied to stage_1/), over its leap program, at action std 0.01 and a learning rate of 1e-5.
# Runs, or resumes, the stages in order (results/leap_prior/run.sh per stage).
#   bash results/paper_leap_zero/run.sh
cd "$(dirname "$0")/../.."
[ -f results/paper_leap_zero/stage_1/best.pt ] || { mkdir -p results/paper_leap_zero/stage_1 && \
  cp results/leap_zero/stage_1/{best.pt,config.json,summary.json,metrics.csv} results/paper_leap_zero/stage_1/; }
export DIR=results/paper_leap_zero GAP=0.9 PROGRAM=results/leap_capability/from_sync/best.json
for stage in 2 3; do
  STAGE=$stage ITERATIONS=60 EXTRA="--ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5" \
    bash results/leap_prior/run.sh prior || exit 1
done
