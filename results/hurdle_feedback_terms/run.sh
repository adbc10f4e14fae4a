#!/bin/bash
# The hurdle's leap search continued from results/hurdle_gx/feedback_lidar/best.json on the LiDAR's
# edge: with the program's eight feedback gains (control), or with six more (more): each pair's
# knees on the pitch and the hips on the roll, right against left, each on the angle and its rate.
# Same seed and budget; then 100 random hurdle positions each, on the LiDAR's edge.
#   bash results/hurdle_feedback_terms/run.sh control|more
cd "$(dirname "$0")/../.."
ARM=${1:?usage: $0 control|more}
case $ARM in
  control) TERMS="" ;;
  more) TERMS="--attitude-feedback --feedback-terms roll_abduction_p roll_abduction_d roll_knee_p roll_knee_d \
    pitch_front_hip_p pitch_front_hip_d pitch_rear_hip_p pitch_rear_hip_d \
    pitch_front_knee_p pitch_front_knee_d pitch_rear_knee_p pitch_rear_knee_d roll_hip_p roll_hip_d" ;;
  *) echo "unknown arm $ARM" >&2; exit 2 ;;
esac
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
H="--course hurdle --gap-size 0.45 --gap-start-range 2.0 3.0 --lidar-edge $UNPERT"
python -m train.leap_search --start results/hurdle_gx/feedback_lidar/best.json $H $TERMS --gap-sizes 0.45 \
  --fall-cost 0.1 --population 32 --starts 16 --generations 8 --init-std 0.05 --final-candidates 4 --seed 42 \
  --out results/hurdle_feedback_terms/$ARM || exit 1
python -m train.leap_search --evaluate results/hurdle_feedback_terms/$ARM/best.json $H --evaluation-starts 100 \
  --json results/hurdle_feedback_terms/eval_$ARM.json
