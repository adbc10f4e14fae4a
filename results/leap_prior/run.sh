#!/bin/bash
# Stage 1 at a 0.7 m gap with PPO over the phase-synchronised leap program (--leap-program: a zero
# action runs the program), 4 members x 128 envs, 38 iterations, into results/leap_prior/prior. The
# control, PPO over the program's gait alone, is results/teach_ab/run.sh control. The follow-ups'
# commands are in the README. Run again, a finished stage says so in one line.
#   bash results/leap_prior/run.sh [more train.stage options: --resume continues an interrupted run]
cd "$(dirname "$0")/../.."
python -m train.stage --stage 1 --num-envs 512 --population 4 --eval-envs-per-member 16 --ppo.init-noise-std 0.1 \
  --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 --mentor-ranges.m4 0.0 0.1 \
  --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --leap-program results/phase_sync/search_sync/best.json \
  --gap-size 0.7 --iterations 38 --run-dir results/leap_prior/prior "$@"
