#!/bin/bash
# Stage 2 at the 0.9 m gap from the 0.9 m stage-1 policy (results/leap_zero, copied to stage_1/),
# as results/paper_leap_zero/run.sh, with the gap start on levels (2 m to 3 m in steps of 5 cm, down on a
# fall into the gap) instead of the paper's linear U(2, 2 -> 3 m). Runs, or resumes, the stage.
#   bash results/start_levels/run.sh          (ITERATIONS: 60 by default)
cd "$(dirname "$0")/../.."
[ -f results/start_levels/stage_1/best.pt ] || { mkdir -p results/start_levels/stage_1 && \
  cp results/leap_zero/stage_1/{best.pt,config.json,summary.json,metrics.csv} results/start_levels/stage_1/; } || exit 1
export DIR=results/start_levels GAP=0.9 PROGRAM=results/leap_capability/from_sync/best.json
STAGE=2 ITERATIONS=${ITERATIONS:-60} EXTRA="--ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 \
  --gap-curriculum levels --gap-levels.quantity start --gap-levels.low 2.0 --gap-levels.step 0.05 \
  --gap-levels.demote fell_in" \
  bash results/leap_prior/run.sh prior
