#!/bin/bash
# Stages 1-3 of the mentor pipeline on the hurdle course (a 0.2 m hurdle in a 0.45 m gap), from
# the 0.5 m gap's stage-1 policy; each resumable.
cd "$(dirname "$0")/../.."
RUN=results/paper_hurdle
SOURCE=results/paper_05/stage_1/best.pt
GAIT=$(python -c "import json; print(*json.load(open('results/leap/levels/stage_1/config.json'))['args']['pmtg']['gait'])")
COMMON="--course hurdle --num-envs 512 --population 4 --eval-envs-per-member 16 \
  --ppo.init-noise-std 0.1 --pmtg.leg-offsets 0 0 0.5 0.5 --pmtg.gait $GAIT \
  --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 \
  --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --seed 0 --run-dir $RUN \
  --ppo.learning-rate 1e-4"
run() {  # stage, extra options
  local s=$1; shift
  if [ -f $RUN/stage_$s/summary.json ]; then return 0; fi
  local resume=""; [ -f $RUN/stage_$s/last.pt ] && resume="--resume"
  python -m train.stage --stage $s $COMMON "$@" $resume || exit 1
}
run 1 --iterations 40 --init-from $SOURCE
run 2 --iterations 40
run 3 --iterations 40
