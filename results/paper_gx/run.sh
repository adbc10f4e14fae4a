#!/bin/bash
# The paper's three stages at the 0.9 m gap over the leap program that results/leap_gx searched
# over random gap starts ($PROGRAM, results/leap_gx/search/best.json by default). Stage 1 is two
# iterations from a policy whose action starts at exactly zero (the program alone), to pick the
# mentor; stages 2 and 3 are results/paper_leap_zero's: action std 0.01, learning rate from 1e-5, 60
# iterations each. Runs, or resumes, the stages in order (results/leap_prior/run.sh per stage).
#   bash results/paper_gx/run.sh [last stage: 1, 2 or 3]
cd "$(dirname "$0")/../.."
export DIR=results/paper_gx GAP=0.9 PROGRAM=${PROGRAM:-results/leap_gx/search/best.json}
LOW_NOISE="--ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5"
stage() {  # stage, iterations, extra options
  STAGE=$1 ITERATIONS=$2 EXTRA="$LOW_NOISE $3" bash results/leap_prior/run.sh prior || exit 1
}
stage 1 2 "--ppo.policy-output-gain 0"
[ "${1:-3}" -ge 2 ] && stage 2 60
[ "${1:-3}" -ge 3 ] && stage 3 60
exit 0
