#!/bin/bash
# The paper's stages 2 and 3 at the 0.9 m gap from the 0.9 m stage-1 policy of results/leap_zero,
# over its leap program, at action std 0.01 and a learning rate of 1e-5. The policy is copied to
# stage_1/ while stage 2 has yet to run (the tree keeps no results/leap_zero/stage_1/best.pt:
# restore it from the git history first). Runs the stages in order; a finished one says so in one
# line.
#   bash results/paper_leap_zero/run.sh
set -e
cd "$(dirname "$0")/../.."
[ -f results/paper_leap_zero/stage_2/summary.json ] || [ -f results/paper_leap_zero/stage_1/best.pt ] || {
  mkdir -p results/paper_leap_zero/stage_1
  cp results/leap_zero/stage_1/{best.pt,config.json,summary.json,metrics.csv} results/paper_leap_zero/stage_1/
}
for stage in 2 3; do
  python -m train.stage --stage $stage --iterations 60 --num-envs 512 --population 4 --eval-envs-per-member 16 \
    --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 \
    --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 \
    --leap-program results/leap_capability/from_sync/best.json --gap-size 0.9 --run-dir results/paper_leap_zero
done
