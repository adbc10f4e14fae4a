#!/bin/bash
# Stage 2 at the 0.9 m gap from the 0.9 m stage-1 policy of results/leap_zero, as
# results/paper_leap_zero/run.sh, with the gap start on levels (2 m to 3 m in steps of 5 cm, down on
# a fall into the gap) instead of the paper's linear U(2, 2 -> 3 m). The policy is copied to
# stage_1/ while stage 2 has yet to run (the tree keeps no results/leap_zero/stage_1/best.pt:
# restore it from the git history first). Run again, a finished stage says so in one line.
#   bash results/start_levels/run.sh   (ITERATIONS: 60 by default; more train.stage options after it)
set -e
cd "$(dirname "$0")/../.."
[ -f results/start_levels/stage_2/summary.json ] || [ -f results/start_levels/stage_1/best.pt ] || {
  mkdir -p results/start_levels/stage_1
  cp results/leap_zero/stage_1/{best.pt,config.json,summary.json,metrics.csv} results/start_levels/stage_1/
}
python -m train.stage --stage 2 --iterations ${ITERATIONS:-60} --num-envs 512 --population 4 --eval-envs-per-member 16 \
  --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 \
  --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --ppo.init-noise-std 0.01 --ppo.learning-rate 1e-5 \
  --gap-curriculum levels --gap-levels.quantity start --gap-levels.low 2.0 --gap-levels.step 0.05 \
  --gap-levels.demote fell_in --leap-program results/leap_capability/from_sync/best.json --gap-size 0.9 \
  --run-dir results/start_levels "$@"
