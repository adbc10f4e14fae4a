#!/bin/bash
# The paper's three stages at the 0.9 m gap over the leap program that results/leap_gx searched
# over random gap starts ($PROGRAM, results/leap_gx/search/best.json by default). Stage 1 is two
# iterations from a policy whose action starts at exactly zero (the program alone), to pick the
# mentor; stages 2 and 3 are results/paper_leap_zero's: action std 0.01, learning rate from 1e-5, 60
# iterations each. Runs the stages in order; a finished one says so in one line.
#   bash results/paper_gx/run.sh [last stage: 1, 2 or 3]
set -e
cd "$(dirname "$0")/../.."
STAGES="--num-envs 512 --population 4 --eval-envs-per-member 16 --mentor-ranges.m1 0.3 0.7 \
  --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 \
  --search.ranking cleared --ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 \
  --leap-program ${PROGRAM:-results/leap_gx/search/best.json} --gap-size 0.9 --run-dir results/paper_gx"
python -m train.stage --stage 1 --iterations 2 --ppo.policy-output-gain 0 $STAGES
[ "${1:-3}" -lt 2 ] || python -m train.stage --stage 2 --iterations 60 $STAGES
[ "${1:-3}" -lt 3 ] || python -m train.stage --stage 3 --iterations 60 $STAGES
