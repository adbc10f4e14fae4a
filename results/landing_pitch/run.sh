#!/bin/bash
# The 0.5 m leap search continued from results/landing_feedback/feedback_lidar/best.json on the
# LiDAR's edge: with the program's eight feedback gains (control), or with four more, each pair's
# knees on the pitch and the pitch rate (knees). Same seed and budget; then 100 random gap starts
# each, on the LiDAR's edge.
#   bash results/landing_pitch/run.sh control|knees
cd "$(dirname "$0")/../.."
ARM=${1:?usage: $0 control|knees}
case $ARM in
  control) TERMS="" ;;
  knees) TERMS="--attitude-feedback --feedback-terms roll_abduction_p roll_abduction_d roll_knee_p roll_knee_d \
    pitch_front_hip_p pitch_front_hip_d pitch_rear_hip_p pitch_rear_hip_d \
    pitch_front_knee_p pitch_front_knee_d pitch_rear_knee_p pitch_rear_knee_d" ;;
  *) echo "unknown arm $ARM" >&2; exit 2 ;;
esac
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
python -m train.leap_search --start results/landing_feedback/feedback_lidar/best.json --lidar-edge $TERMS \
  --gap-sizes 0.5 --gap-size 0.5 --gap-start-range 2.0 3.0 $UNPERT \
  --population 32 --starts 16 --generations 8 --init-std 0.05 --final-candidates 4 --seed 41 \
  --out results/landing_pitch/$ARM || exit 1
python -m train.leap_search --evaluate results/landing_pitch/$ARM/best.json --lidar-edge --gap-size 0.5 \
  --gap-start-range 2.0 3.0 $UNPERT --evaluation-starts 100 --json results/landing_pitch/eval_$ARM.json
