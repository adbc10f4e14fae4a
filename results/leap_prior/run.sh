#!/bin/bash
# PPO over a leap program (PMTGConfig.leap: a zero action runs the program) at a stage-1 gap of
# $GAP m, with the options of results/teach_ab's control arm (PPO over the same gait alone, the
# same seed and env steps), which is this experiment's control. Resumes where it stopped.
cd "$(dirname "$0")/../.."
PROGRAM=${PROGRAM:-results/phase_sync/search_sync/best.json}
GAP=${GAP:-0.7}
DIR=${DIR:-results/leap_prior/prior}
ITERATIONS=${ITERATIONS:-38}
# the program file's gait, PMTG ranges and program as --pmtg flags
read -r PMTG < <(python - "$PROGRAM" <<'PY'
import sys
from train.leap_search import prior_config
c = prior_config(sys.argv[1])
f = c.leap.family
flags = [
    "--pmtg.leg-offsets", *map(str, c.leg_offsets), "--pmtg.residual", str(c.residual),
    "--pmtg.height", *map(str, c.height), "--pmtg.gait", *map(repr, c.gait),
    "--pmtg.leap.theta", *map(repr, c.leap.theta),
    "--pmtg.leap.family.knot-count", str(f.knot_count),
    "--pmtg.leap.family.trigger-distance", *map(str, f.trigger_distance),
    "--pmtg.leap.family.knot-spacing", *map(str, f.knot_spacing),
    "--pmtg.leap.family.approach-scale", str(f.approach_scale),
    "--pmtg.leap.family.knot-scale", str(f.knot_scale),
    "--pmtg.leap.family." + ("phase-sync" if f.phase_sync else "no-phase-sync"),
    "--pmtg.leap.family.sync-max-offset", str(f.sync_max_offset),
]
print(" ".join(flags))
PY
)
COMMON="--stage 1 --num-envs 512 --population 4 --eval-envs-per-member 16 --ppo.init-noise-std 0.1 \
  --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 \
  --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --seed 0 $PMTG \
  --gap-size $GAP"
[ -f $DIR/stage_1/summary.json ] && exit 0
resume=""; [ -f $DIR/stage_1/last.pt ] && resume="--resume"
python -m train.stage $COMMON --run-dir $DIR --iterations $ITERATIONS $resume
