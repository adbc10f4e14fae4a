#!/bin/bash
# The paper's stages at the 0.5 m gap over the 0.7 m leap program (PMTGConfig.leap), at a low
# action noise: stage 1 warm-started from results/leap_prior/prior's 0.7 m policy, then stages 2
# and 3 from it. Runs, or resumes, the stages in order (results/leap_prior/run.sh per stage).
#   bash results/paper_05_prior/run.sh [last stage: 1, 2 or 3]
cd "$(dirname "$0")/../.."
export DIR=results/paper_05_prior GAP=0.5
LOW_NOISE="--ppo.init-noise-std 0.03 --ppo.learning-rate 1e-4"
stage() {  # stage, iterations, extra options
  STAGE=$1 ITERATIONS=$2 EXTRA="$LOW_NOISE $3" bash results/leap_prior/run.sh prior || exit 1
}
stage 1 30 "--init-from results/leap_prior/prior/stage_1/best.pt"
[ "${1:-3}" -ge 2 ] && stage 2 60
[ "${1:-3}" -ge 3 ] && stage 3 60
exit 0
