#!/bin/bash
# Stage 2 at the 0.9 m gap from the 0.9 m stage-1 policy (results/leap_zero, copied to stage_1/),
# as results/paper_leap_zero/run.sh, with a KL target of 0.1 (10x the default) instead of 0.01.
# Runs, or resumes, the stage.
#   bash results/paper_kl/run.sh
cd "$(dirname "$0")/../.."
[ -f results/paper_kl/stage_1/best.pt ] || { mkdir -p results/paper_kl/stage_1 && \
  cp results/leap_zero/stage_1/{best.pt,config.json,summary.json,metrics.csv} results/paper_kl/stage_1/; } || exit 1
export DIR=results/paper_kl GAP=0.9 PROGRAM=results/leap_capability/from_sync/best.json
STAGE=2 ITERATIONS=${ITERATIONS:-60} EXTRA="--ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 --ppo.desired-kl 0.1" \
  bash results/leap_prior/run.sh prior
