#!/bin/bash
# The paper's three stages at the 0.5 m gap over the continued leap search of results/leap_gx
# (results/leap_gx/search_0.5_more/best.json), as results/paper_05_gx/run.sh. Stage 1 is two
# iterations from a policy whose action starts at exactly zero (the program alone), to pick the
# mentor; stages 2 and 3 at action std 0.01, learning rate from 1e-5, 40 iterations each. Runs, or
# resumes, the stages in order (results/leap_prior/run.sh per stage).
#   bash results/paper_05_gx_more/run.sh [last stage: 1, 2 or 3]
# DIR, PROGRAM, GAP and COURSE run the same stages into another directory, over another program
# file, at another gap or on the hurdle course (COURSE=hurdle GAP=0.45); STAGE3_ITERATIONS sets
# stage 3's iterations.
cd "$(dirname "$0")/../.."
export DIR=${DIR:-results/paper_05_gx_more} GAP=${GAP:-0.5} PROGRAM=${PROGRAM:-results/leap_gx/search_0.5_more/best.json}
LOW_NOISE="--ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5"
stage() {  # stage, iterations, extra options
  STAGE=$1 ITERATIONS=$2 EXTRA="$LOW_NOISE $3" bash results/leap_prior/run.sh prior || exit 1
}
stage 1 2 "--ppo.policy-output-gain 0"
[ "${1:-3}" -ge 2 ] && stage 2 40
[ "${1:-3}" -ge 3 ] && stage 3 "${STAGE3_ITERATIONS:-40}"
exit 0
