#!/usr/bin/env bash
# Paper Fig. 4 (and Fig. 5): ipp vs coverage vs random on the tank, mGP prior, 30 trials each.
# Usage: experiments/fig4_planners.sh [RESULTS_DIR] [extra Hydra overrides, e.g. trials=5]
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:-results/fig4}
sweep experiment=planners results_dir="$out" "${@:2}"
ipp figures "$out" --out "$out/_figures"
exit $status
