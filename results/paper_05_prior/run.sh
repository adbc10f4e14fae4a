#!/bin/bash
# The paper's stages at the 0.5 m gap over the 0.7 m leap program (--leap-program), at a low
# action noise: stage 1 warm-started from results/leap_prior/prior's 0.7 m policy, then stages 2
# and 3 from it. Runs the stages in order; a finished one says so in one line.
#   bash results/paper_05_prior/run.sh [last stage: 1, 2 or 3]
set -e
cd "$(dirname "$0")/../.."
STAGES="--num-envs 512 --population 4 --eval-envs-per-member 16 --mentor-ranges.m1 0.3 0.7 \
  --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 \
  --search.ranking cleared --ppo.init-noise-std 0.03 --ppo.learning-rate 1e-4 \
  --leap-program results/phase_sync/search_sync/best.json --gap-size 0.5 --run-dir results/paper_05_prior"
python -m train.stage --stage 1 --iterations 30 --init-from results/leap_prior/prior/stage_1/best.pt $STAGES
[ "${1:-3}" -lt 2 ] || python -m train.stage --stage 2 --iterations 60 $STAGES
[ "${1:-3}" -lt 3 ] || python -m train.stage --stage 3 --iterations 60 $STAGES
