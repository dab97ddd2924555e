#!/usr/bin/env bash
# The whole paper: Fig. 4, Fig. 6 and Fig. 8 one after the other, each with its figures.
# Usage: experiments/paper.sh [RESULTS_ROOT] [extra Hydra overrides for every sweep, e.g. trials=5]
set -euo pipefail
root=${1:-results}
here=$(dirname "$0")
"$here/fig4_planners.sh" "$root/fig4" "${@:2}"
"$here/fig6_priors.sh" "$root/fig6" "${@:2}"
"$here/fig8_airliner.sh" "$root/fig8" "${@:2}"
