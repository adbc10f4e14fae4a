#!/bin/bash
# The A/B of the mentor's checkpoint in the leap search (train.leap_search --mentor-checkpoint)
# against the same search without it: from the plain gait, at 0.5, 0.7 and 0.9 m, at seeds 0, 1
# and 2, with the options of the gap task's first leap search (train/jump_tasks.py, leap_0.7: 48
# programs x 4 starts x 12 generations, init std 0.5, the phase sync at 3.9 rad, 1.5-6 Hz, floors
# of friction 0.4-1.0, 2.6 s episodes settled 0.3 s). One search a line; each writes its own folder.
#   bash results/mentor_search/run.sh [GAIT]   # GAIT: a gait program file under the repository root
#                                              # (results/gait/best.json)
# Run again, it reports the finished searches and resumes one that was cut short (--resume). OUT
# (default results/mentor_search) and EXTRA (options appended to every search) may be set.
set -euo pipefail
cd "$(dirname "$0")/../.."
GAIT=${1:-results/gait/best.json}  # relative to the repository root, as the searches record it
OUT=${OUT:-results/mentor_search}
EXTRA=${EXTRA:-}
FIRST="--gait $GAIT --sync-phase 3.9 --course gap --gap-size 0.9 --fall-cost 0.5 --frequency 1.5 6.0 \
    --perturbation.friction 0.4 1.0 --algorithm cem --population 48 --starts 4 --generations 12 \
    --init-std 0.5 --seconds 2.6 --settle-seconds 0.3"
MENTOR="--mentor-checkpoint --mentor.groups 4 --mentor.interval 3 --mentor.bonus 1.0"
python -m train.leap_search $FIRST --gap-sizes 0.5 --seed 0 $EXTRA --out $OUT/plain_0.5_seed0 --resume
python -m train.leap_search $FIRST --gap-sizes 0.5 --seed 0 $MENTOR $EXTRA --out $OUT/mentor_0.5_seed0 --resume
python -m train.leap_search $FIRST --gap-sizes 0.5 --seed 1 $EXTRA --out $OUT/plain_0.5_seed1 --resume
python -m train.leap_search $FIRST --gap-sizes 0.5 --seed 1 $MENTOR $EXTRA --out $OUT/mentor_0.5_seed1 --resume
python -m train.leap_search $FIRST --gap-sizes 0.5 --seed 2 $EXTRA --out $OUT/plain_0.5_seed2 --resume
python -m train.leap_search $FIRST --gap-sizes 0.5 --seed 2 $MENTOR $EXTRA --out $OUT/mentor_0.5_seed2 --resume
python -m train.leap_search $FIRST --gap-sizes 0.7 --seed 0 $EXTRA --out $OUT/plain_0.7_seed0 --resume
python -m train.leap_search $FIRST --gap-sizes 0.7 --seed 0 $MENTOR $EXTRA --out $OUT/mentor_0.7_seed0 --resume
python -m train.leap_search $FIRST --gap-sizes 0.7 --seed 1 $EXTRA --out $OUT/plain_0.7_seed1 --resume
python -m train.leap_search $FIRST --gap-sizes 0.7 --seed 1 $MENTOR $EXTRA --out $OUT/mentor_0.7_seed1 --resume
python -m train.leap_search $FIRST --gap-sizes 0.7 --seed 2 $EXTRA --out $OUT/plain_0.7_seed2 --resume
python -m train.leap_search $FIRST --gap-sizes 0.7 --seed 2 $MENTOR $EXTRA --out $OUT/mentor_0.7_seed2 --resume
python -m train.leap_search $FIRST --gap-sizes 0.9 --seed 0 $EXTRA --out $OUT/plain_0.9_seed0 --resume
python -m train.leap_search $FIRST --gap-sizes 0.9 --seed 0 $MENTOR $EXTRA --out $OUT/mentor_0.9_seed0 --resume
python -m train.leap_search $FIRST --gap-sizes 0.9 --seed 1 $EXTRA --out $OUT/plain_0.9_seed1 --resume
python -m train.leap_search $FIRST --gap-sizes 0.9 --seed 1 $MENTOR $EXTRA --out $OUT/mentor_0.9_seed1 --resume
python -m train.leap_search $FIRST --gap-sizes 0.9 --seed 2 $EXTRA --out $OUT/plain_0.9_seed2 --resume
python -m train.leap_search $FIRST --gap-sizes 0.9 --seed 2 $MENTOR $EXTRA --out $OUT/mentor_0.9_seed2 --resume
