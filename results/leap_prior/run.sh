#!/bin/bash
# Stage $STAGE (1 by default) on the $COURSE course (gap, or hurdle) at a gap of $GAP m with PPO
# over a leap program (PMTGConfig.leap: a zero action runs the program), or over the program's
# gait alone (the control: results/teach_ab's control arm at 0.7 m, the same options). Resumes
# where it stopped. SEED sets the run's seed (0).
#   bash results/leap_prior/run.sh prior|control     (EXTRA: more train.stage options)
cd "$(dirname "$0")/../.."
ARM=${1:?usage: $0 prior|control}
PROGRAM=${PROGRAM:-results/phase_sync/search_sync/best.json}
GAP=${GAP:-0.7}
COURSE=${COURSE:-gap}
DIR=${DIR:-results/leap_prior/$ARM}
ITERATIONS=${ITERATIONS:-38}
STAGE=${STAGE:-1}
# the program file's gait, PMTG ranges and program as --pmtg flags
read -r PMTG < <(python - "$PROGRAM" "$ARM" <<'PY'
import dataclasses
import sys
from train.leap_search import prior_config
c = prior_config(sys.argv[1])
flags = [
    "--pmtg.leg-offsets", *map(str, c.leg_offsets), "--pmtg.residual", str(c.residual),
    "--pmtg.height", *map(str, c.height), "--pmtg.frequency", *map(str, c.frequency),
    "--pmtg.gait", *map(repr, c.gait),
]
def family_flags(family):  # every field of the program's family as a flag
    flags = []
    for field in dataclasses.fields(family):
        name, value = field.name.replace("_", "-"), getattr(family, field.name)
        if isinstance(value, bool):
            flags.append(f"--pmtg.leap.family.{'' if value else 'no-'}{name}")
        else:
            flags += [f"--pmtg.leap.family.{name}", *map(str, value if isinstance(value, tuple) else (value,))]
    return flags
prior = [
    "--pmtg.leap.theta", *map(repr, c.leap.theta), *family_flags(c.leap.family),
    "--pmtg.leap." + ("lidar-edge" if c.leap.lidar_edge else "no-lidar-edge"),
]
print(" ".join(flags + prior * (sys.argv[2] == "prior")))
PY
)
COMMON="--stage $STAGE --num-envs 512 --population 4 --eval-envs-per-member 16 --ppo.init-noise-std 0.1 \
  --mentor-ranges.m1 0.3 0.7 --mentor-ranges.m2 0.25 0.35 --mentor-ranges.m3 0.1 0.3 \
  --mentor-ranges.m4 0.0 0.1 --mentor-ranges.m5 0.1 0.15 --search.ranking cleared --seed ${SEED:-0} $PMTG \
  --course $COURSE --gap-size $GAP ${EXTRA:-}"
# a run with its training state resumes (and extends to a larger ITERATIONS); a finished one without it is kept
resume=""; [ -f $DIR/stage_$STAGE/last.pt ] && resume="--resume"
[ -z "$resume" ] && [ -f $DIR/stage_$STAGE/summary.json ] && exit 0
python -m train.stage $COMMON --run-dir $DIR --iterations $ITERATIONS $resume
