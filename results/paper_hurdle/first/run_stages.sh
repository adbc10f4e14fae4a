#!/bin/bash
# The paper's three stages on the hurdle course (a 0.2 m hurdle in a 0.45 m gap) over the hurdle's
# leap program searched on random hurdle positions with the LiDAR's edge
# (results/hurdle_gx/feedback_lidar/best.json): the program reads that edge in every stage
# (PMTGConfig.leap.lidar_edge, from the file). As results/paper_05_gx_more/run.sh runs them: stage 1
# two iterations from the program alone to pick the mentor, stages 2 and 3 at action std 0.01,
# learning rate from 1e-5, 40 iterations each. A finished stage says so in one line.
#   bash results/paper_hurdle/first/run_stages.sh
cd "$(dirname "$0")/../../.."
DIR=results/paper_hurdle/first COURSE=hurdle GAP=0.45 PROGRAM=${PROGRAM:-results/hurdle_gx/feedback_lidar/best.json} \
  bash results/paper_05_gx_more/run.sh 3
