#!/bin/bash
# The 0.5 m leap search continued from results/landing_feedback/feedback_lidar/best.json on the
# LiDAR's edge, with the phase sync's largest frequency offset at the program's 1.5 Hz (control)
# or at 2.5 Hz (wide); same seed and budget. Then 100 random gap starts each.
#   bash results/sync_range/run.sh control|wide
cd "$(dirname "$0")/../.."
ARM=${1:?usage: $0 control|wide}
case $ARM in control) OFFSET=1.5 ;; wide) OFFSET=2.5 ;; *) echo "unknown arm $ARM" >&2; exit 2 ;; esac
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
python -m train.leap_search --start results/landing_feedback/feedback_lidar/best.json --lidar-edge \
  --sync-max-offset $OFFSET --gap-sizes 0.5 --gap-size 0.5 --gap-start-range 2.0 3.0 $UNPERT \
  --population 32 --starts 16 --generations 12 --init-std 0.05 --final-candidates 4 --seed 41 \
  --out results/sync_range/$ARM || exit 1
python -m train.leap_search --evaluate results/sync_range/$ARM/best.json --lidar-edge --gap-size 0.5 \
  --gap-start-range 2.0 3.0 $UNPERT --evaluation-starts 100 --json results/sync_range/eval_$ARM.json
