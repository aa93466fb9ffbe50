#!/usr/bin/env bash
# The README's animations of the three case studies: 4 rollouts of each trained policy (its best
# checkpoint) from random initial states, drawn in the tube and marked SAT or VIOLATED by the STL
# monitor. Each takes well under 30 s on the 2-core CPU and makes a GIF of under 1 MB.
#
#   python -m stt_rl.train experiments/turtlebot.toml      # and spacecraft.toml, cartpole.toml
#   bash experiments/figures/render_case_studies.sh [RUNS]  # RUNS: where the runs are (default runs/)
set -euo pipefail
cd "$(dirname "$0")/../.."
runs=${1:-runs}
python=${PYTHON:-python}
for case in turtlebot spacecraft cartpole; do
    "$python" -m stt_rl.render "$runs/$case" --episodes 4 --fps 15 -o "experiments/figures/$case.gif"
done
