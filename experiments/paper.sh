#!/usr/bin/env bash
# The whole paper: Fig. 4 + Fig. 6 (tank) and Fig. 8 (airliner), each with its figures.
# Usage: experiments/paper.sh [RESULTS_ROOT] [extra Hydra overrides for every sweep, e.g. trials=5]
#
# Fig. 4's ipp arm and Fig. 6's mGP arm are the same 30 trials (tank, mGP prior, ipp planner, same seeds):
# both tank sweeps write to one folder under one experiment name, so the second finds those trials already
# complete and runs only identity and SPD; the figures command draws Fig. 4 and Fig. 6 from that folder.
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
root=${1:-results}
here=$(dirname "$0")
tank="$root/tank"
sweep experiment=planners experiment_name=tank results_dir="$tank" "${@:2}"
sweep experiment=priors experiment_name=tank results_dir="$tank" "${@:2}"
ipp figures "$tank" --out "$tank/_figures"
allow_failed_trials "$here/fig8_airliner.sh" "$root/fig8" "${@:2}"
exit $status
