#!/usr/bin/env bash
# Reproduce the paper's figures: train every method x reward set x ground x seed with train.py,
# then draw Figs. 4, 6, 8 (learning curves), Fig. 7 (success-eval) and Fig. 8 (gait-eval).
#
#   scripts/reproduce_paper.sh --dry_run                       # the plan (hours from measured rates) and its commands
#   scripts/reproduce_paper.sh                                 # paper scale: 4 seeds x 1000 flat / 1500 rough
#   scripts/reproduce_paper.sh --seeds_together 1              # one seed per process (the default: a task's 4 seeds in one)
#   scripts/reproduce_paper.sh --seeds 2 --iterations 300      # reduced scale (logs/ and figures/ per scale)
#   scripts/reproduce_paper.sh --stage figures                 # only the figure commands (runs exist)
#   scripts/reproduce_paper.sh --max_wall_time 3000            # stop cleanly in time; the same command again resumes
#   scripts/reproduce_paper.sh --env sim.dt=0.0005 --env sim.substeps=10   # 2 kHz physics (own logs)
#
# All options: python -m hexwarp.experiments.protocol --help. The protocol itself (which runs feed
# which figure) is data in hexwarp/experiments/paper.py.
set -euo pipefail
cd "$(dirname "$0")/.."
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
exec python -m hexwarp.experiments.protocol "$@"
