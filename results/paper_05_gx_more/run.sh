#!/bin/bash
# The paper's three stages at the 0.5 m gap over the continued leap search of results/leap_gx
# (results/leap_gx/search_0.5_more/best.json), as results/paper_05_gx/run.sh. Stage 1 is two
# iterations from a policy whose action starts at exactly zero (the program alone), to pick the
# mentor; stages 2 and 3 at action std 0.01, learning rate from 1e-5, 40 iterations each. Runs the
# stages in order; a finished one says so in one line and is kept.
#   bash results/paper_05_gx_more/run.sh [last stage: 1, 2 or 3]
# DIR, PROGRAM, GAP, COURSE and SEED run the same stages into another directory, over another program
# file, at another gap, on the hurdle course (COURSE=hurdle GAP=0.45) or at another seed (0);
# STAGE3_ITERATIONS sets stage 3's iterations; EXTRA adds train.stage options to every stage
# (EXTRA=--resume continues an interrupted stage, or extends stage 3 to more STAGE3_ITERATIONS).
set -e
cd "$(dirname "$0")/../.."
STAGES="--num-envs 512 --population 4 --eval-envs-per-member 16 --mentor-ranges.m1 0.3 0.7 \
  --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 \
  --search.ranking cleared --ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 --seed ${SEED:-0} \
  --leap-program ${PROGRAM:-results/leap_gx/search_0.5_more/best.json} --course ${COURSE:-gap} --gap-size ${GAP:-0.5} \
  --run-dir ${DIR:-results/paper_05_gx_more} ${EXTRA:-}"
python -m train.stage --stage 1 --iterations 2 --ppo.policy-output-gain 0 $STAGES
[ "${1:-3}" -lt 2 ] || python -m train.stage --stage 2 --iterations 40 $STAGES
[ "${1:-3}" -lt 3 ] || python -m train.stage --stage 3 --iterations "${STAGE3_ITERATIONS:-40}" $STAGES
