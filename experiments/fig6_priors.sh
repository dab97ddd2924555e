#!/usr/bin/env bash
# Paper Fig. 6: mGP vs identity vs random-SPD priors, ipp planner, tank, 30 trials each.
# Usage: experiments/fig6_priors.sh [RESULTS_DIR] [extra Hydra overrides]
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:-results/fig6}
sweep experiment=priors results_dir="$out" "${@:2}"
ipp figures "$out" --out "$out/_figures"
exit $status
