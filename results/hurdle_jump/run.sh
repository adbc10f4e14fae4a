#!/usr/bin/env bash
# The landing reset on the hurdle's best program (results/hurdle_height/climb_seed46), on the LiDAR's
# edge over random hurdle positions U(2, 3) m, unperturbed starts:
#   bash results/hurdle_jump/run.sh grid      # the landing phase over a grid, evaluation seed 1
#   bash results/hurdle_jump/run.sh grid_noise  # ... near the best, under action noise 0.01
#   bash results/hurdle_jump/run.sh grid_0.9  # the reset on the 0.9 m gap's program, evaluation seed 1
#   bash results/hurdle_jump/run.sh evaluate  # the chosen phase and the program without it, seed 0
#   bash results/hurdle_jump/run.sh sync      # the reset program's phase sync narrower, wider or biased, seed 0
#   bash results/hurdle_jump/run.sh chaos     # the reset program over hurdle positions 2 cm, 0.2 mm and 0 apart
#   bash results/hurdle_jump/run.sh search    # searched on from the program with the reset [SEED=N]
#   bash results/hurdle_jump/run.sh ranked    # the same at twice the starts per program, half the programs
#   bash results/hurdle_jump/run.sh touch     # search's, with a cost for a toe on the hurdle's top
#   bash results/hurdle_jump/run.sh wide      # search's at an initial std of 0.15
#   bash results/hurdle_jump/run.sh noisy     # search's under action noise 0.01 (a policy's exploration)
#   bash results/hurdle_jump/run.sh closed    # search's over the closed-loop numbers only [STD=0.05]
#   bash results/hurdle_jump/run.sh closed_more  # closed's at std 0.15 searched on from its best [FROM, INTO, SEED]
#   bash results/hurdle_jump/run.sh confirm   # the reset program and the closed ones over 300 positions, seed 1
#   bash results/hurdle_jump/run.sh stages    # the paper's stages over the program with the reset [SEED=N]
#   bash results/hurdle_jump/run.sh longer    # ... their stage 3 run on to 120 iterations
#   bash results/hurdle_jump/run.sh stages_wide  # the same stages over wide's program [SEED=N]
#   bash results/hurdle_jump/run.sh stages_closed  # ... over closed's program at std 0.15 [SEED, FROM, DIR]
set -euo pipefail
cd "$(dirname "$0")/../.."
OUT=results/hurdle_jump
PROGRAM=results/hurdle_height/climb_seed46/best.json
PHASE=4.5  # between the grid's two best, 4.4 and 4.65 rad
UNPERT="--perturbation.joint-noise 0 --perturbation.push-speed 0 --perturbation.yaw-rate 0 --perturbation.friction 0.5 0.5"
EVAL="--course hurdle --gap-size 0.45 --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --evaluation-starts 100"
SEARCH="--course hurdle --gap-sizes 0.45 --gap-size 0.45 --fall-cost 0.1 --gap-start-range 2.0 3.0 \
    --lidar-edge $UNPERT --init-std 0.05 --final-candidates 4 --score-success"
# search's over the closed-loop numbers only: the feedback gains and the two phases; the knots, the
# trigger and the run-up kept. closed_search START STD SEED OUT
closed_search() {
    local feedback="roll_abduction_p roll_abduction_d roll_knee_p roll_knee_d pitch_front_hip_p pitch_front_hip_d
        pitch_rear_hip_p pitch_rear_hip_d pitch_front_knee_p pitch_front_knee_d pitch_rear_knee_p
        pitch_rear_knee_d roll_hip_p roll_hip_d"
    python -m train.leap_search --start $1 $SEARCH --population 32 --starts 16 --generations 8 --init-std $2 \
        --searched $feedback trigger_phase landing_phase --seed $3 --out $4
}
case "$1" in
grid)
    mkdir -p $OUT/grid
    for phase in none 3.9 4.15 4.4 4.65 4.9 5.15 5.4 5.65 5.9; do
        reset=""
        [ "$phase" != none ] && reset="--landing-phase $phase"
        python -m train.leap_search --evaluate $PROGRAM $EVAL --seed 1 $reset --json $OUT/grid/eval_$phase.json
    done
    ;;
grid_noise)
    mkdir -p $OUT/grid_noise
    for phase in none 4.15 4.4 4.65 4.9 5.15; do
        reset=""
        [ "$phase" != none ] && reset="--landing-phase $phase"
        python -m train.leap_search --evaluate $PROGRAM $EVAL --seed 1 $reset --action-noise 0.01 \
            --json $OUT/grid_noise/eval_$phase.json
    done
    ;;
grid_0.9)
    mkdir -p $OUT/grid_0.9
    for phase in none 0.0 1.05 2.1 3.14 4.19 5.24; do
        reset=""
        [ "$phase" != none ] && reset="--landing-phase $phase"
        python -m train.leap_search --evaluate results/score_success/search_0.9_success/best.json --gap-size 0.9 \
            --gap-start-range 2.0 3.0 --lidar-edge $UNPERT --evaluation-starts 100 --seed 1 $reset \
            --json $OUT/grid_0.9/eval_$phase.json
    done
    ;;
sync)
    mkdir -p $OUT/sync
    for offset in 0.5 1.0 2.0 2.5; do
        python -m train.leap_search --evaluate $OUT/eval_reset.json $EVAL --seed 0 --sync-max-offset $offset \
            --json $OUT/sync/eval_max_offset_$offset.json
    done
    for bias in -0.5 0.5; do
        python -m train.leap_search --evaluate $OUT/eval_reset.json $EVAL --seed 0 --sync-bias $bias \
            --json $OUT/sync/eval_bias_$bias.json
    done
    ;;
chaos)
    mkdir -p $OUT/chaos
    ALONG="--course hurdle --gap-size 0.45 $UNPERT --evaluation-starts 100 --seed 0"
    run() { python -m train.leap_search --evaluate $OUT/eval_reset.json $ALONG "$@"; }
    run --lidar-edge --gap-start-range 2.5 2.52 --json $OUT/chaos/eval_lidar_2cm.json
    run --lidar-edge --gap-start-range 2.5 2.5002 --json $OUT/chaos/eval_lidar_0.2mm.json
    run --lidar-edge --gap-start-range 2.5 2.5 --json $OUT/chaos/eval_lidar_same.json
    run --gap-start-range 2.5 2.5002 --json $OUT/chaos/eval_course_0.2mm.json
    run --gap-start-range 2.0 3.0 --json $OUT/chaos/eval_course.json
    ;;
evaluate)
    for noise in 0 0.01; do
        suffix=""
        [ "$noise" != 0 ] && suffix="_noise"
        python -m train.leap_search --evaluate $PROGRAM $EVAL --landing-phase $PHASE --action-noise $noise \
            --json $OUT/eval_reset$suffix.json
        python -m train.leap_search --evaluate $PROGRAM $EVAL --action-noise $noise --json $OUT/eval_plain$suffix.json
    done
    ;;
search)
    python -m train.leap_search --start $OUT/eval_reset.json $SEARCH --population 32 --starts 16 --generations 8 \
        --seed ${SEED:-46} --out $OUT/search_reset${SEED:+_seed$SEED}
    ;;
ranked)
    python -m train.leap_search --start $OUT/eval_reset.json $SEARCH --population 16 --starts 32 \
        --elite-fraction 0.25 --generations 10 --seed ${SEED:-47} --out $OUT/search_ranked${SEED:+_seed$SEED}
    ;;
touch)
    python -m train.leap_search --start $OUT/eval_reset.json $SEARCH --population 32 --starts 16 --generations 8 \
        --hurdle-touch-cost 0.3 --seed ${SEED:-46} --out $OUT/search_touch${SEED:+_seed$SEED}
    ;;
wide)
    python -m train.leap_search --start $OUT/eval_reset.json $SEARCH --population 32 --starts 16 --generations 8 \
        --init-std 0.15 --seed ${SEED:-46} --out $OUT/search_wide${SEED:+_seed$SEED}
    ;;
closed)
    closed_search $OUT/eval_reset.json ${STD:-0.05} ${SEED:-46} $OUT/search_closed${STD:+_std$STD}${SEED:+_seed$SEED}
    ;;
closed_more)  # FROM and INTO: the search's start and its directory under $OUT
    closed_search $OUT/${FROM:-search_closed_std0.15}/best.json 0.15 ${SEED:-47} $OUT/${INTO:-search_closed_more}
    ;;
confirm)
    mkdir -p $OUT/confirm
    for name in reset search_closed_std0.15 search_closed_more search_closed_more2; do
        program=$OUT/$name/best.json
        [ $name = reset ] && program=$OUT/eval_reset.json
        python -m train.leap_search --evaluate $program ${EVAL/--evaluation-starts 100/--evaluation-starts 300} \
            --seed 1 --json $OUT/confirm/eval_$name.json
    done
    ;;
noisy)
    python -m train.leap_search --start $OUT/eval_reset.json $SEARCH --population 32 --starts 16 --generations 8 \
        --action-noise 0.01 --seed ${SEED:-46} --out $OUT/search_noisy${SEED:+_seed$SEED}
    ;;
stages)
    DIR=results/paper_hurdle/landing_reset${SEED:+_seed$SEED} COURSE=hurdle GAP=0.45 PROGRAM=$OUT/eval_reset.json \
        bash results/paper_05_gx_more/run.sh 3
    ;;
stages_closed)  # FROM: the program's search directory under $OUT, and the stages' under paper_hurdle; DIR
    FROM=${FROM:-search_closed_std0.15}
    DIR=${DIR:-results/paper_hurdle/${FROM/#search_closed_std0.15/search_closed}${SEED:+_seed$SEED}} COURSE=hurdle \
        GAP=0.45 PROGRAM=$OUT/$FROM/best.json bash results/paper_05_gx_more/run.sh 3
    ;;
stages_wide)
    DIR=results/paper_hurdle/search_wide${SEED:+_seed$SEED} COURSE=hurdle GAP=0.45 PROGRAM=$OUT/search_wide/best.json \
        bash results/paper_05_gx_more/run.sh 3
    ;;
longer)  # resumed in a copy of stages' stage directories (their last.pt kept)
    DIR=results/paper_hurdle/landing_reset_longer COURSE=hurdle GAP=0.45 PROGRAM=$OUT/eval_reset.json \
        STAGE3_ITERATIONS=120 EXTRA=--resume bash results/paper_05_gx_more/run.sh 3
    ;;
*) echo "usage: $0 grid|grid_noise|grid_0.9|sync|chaos|evaluate|search|ranked|touch|wide|noisy|closed|closed_more|confirm|stages|stages_closed|stages_wide|longer" >&2; exit 2 ;;
esac
