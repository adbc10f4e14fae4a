#!/bin/bash
# Teacher A/B at a stage-1 gap of $GAP m: PPO warm-started from a student fit to the leap program's
# noisy episodes, against PPO from the gait alone, at equal env steps (the control gets the
# recording's env steps as extra iterations). Each arm resumes where it stopped.
cd "$(dirname "$0")/../.."
OUT=results/teach_ab
PROGRAM=${PROGRAM:-results/leap_search/wide/best.json}
GAP=${GAP:-0.7}
read -r GAIT < <(python -c "import json; print(*json.load(open('$PROGRAM'))['pmtg']['gait'])")
PMTG="--pmtg.leg-offsets 0 0 0.5 0.5 --pmtg.residual 0.6 --pmtg.height -0.4 0.5 --pmtg.gait $GAIT"
COMMON="--stage 1 --num-envs 512 --population 4 --eval-envs-per-member 16 --ppo.init-noise-std 0.1 \
  --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 \
  --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --seed 0 $PMTG \
  --gap-size $GAP"
ITERATIONS=${ITERATIONS:-30}
teach() {
  [ -f $OUT/teacher/stage_1/best.pt ] && return 0
  python -m train.teach --program $PROGRAM --gap-size $GAP --gap-starts 2.0 2.0 --num-envs 256 \
    --seconds 4 --noise-std 0.05 --ppo.init-noise-std 0.1 --seed 0 --out $OUT/teacher || exit 1
}
arm() {  # run dir, iterations, extra options
  local dir=$1 its=$2; shift 2
  if [ -f $dir/stage_1/summary.json ]; then return 0; fi
  local resume=""; [ -f $dir/stage_1/last.pt ] && resume="--resume"
  python -m train.stage $COMMON --run-dir $dir --iterations $its "$@" $resume || exit 1
}
case "$1" in
  student) teach; arm $OUT/student $ITERATIONS --init-from $OUT/teacher/stage_1/best.pt --ppo.learning-rate 1e-4 ;;
  # 102,400 recorded env steps (256 envs x 4 s) = 8.3 iterations of 512 envs x 24 steps: 8 more
  control) arm $OUT/control $((ITERATIONS + 8)) ;;
  *) echo "usage: $0 student|control"; exit 2 ;;
esac
