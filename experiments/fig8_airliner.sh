#!/usr/bin/env bash
# Paper Fig. 7-8: the airliner, ipp planner, 240 s budget, 30 trials.
# Usage: experiments/fig8_airliner.sh [RESULTS_DIR] [extra Hydra overrides, e.g. planner=ipp,coverage,random]
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:-results/fig8}
sweep experiment=airliner results_dir="$out" "${@:2}"
ipp figures "$out" --out "$out/_figures" --times 60 120 240
exit $status
