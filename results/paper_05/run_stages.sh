#!/bin/bash
# Stages 1-3 of the mentor pipeline at a 0.5 m final gap, then the baseline; each resumable.
cd /work/main
RUN=results/paper_05
GAIT=$(python -c "import json; print(*json.load(open('results/leap/levels/stage_1/config.json'))['args']['pmtg']['gait'])")
COMMON="--num-envs 512 --population 4 --eval-envs-per-member 16 --gap-size 0.5 \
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
run 1 --iterations 60 --init-from results/leap/levels/stage_1/best.pt
run 2 --iterations 60
run 3 --iterations 60
# the baseline: no mentor, the final task from the start, the same source policy and the stages' total env steps
run baseline --iterations 180 --init-from results/leap/levels/stage_1/best.pt
