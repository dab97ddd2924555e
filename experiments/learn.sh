#!/usr/bin/env bash
# Issue 16: hyperparameters learned in flight. Fixed vs learned (prior.learn=false,true) σ_f² and length scale when
# the truth is a draw of the mesh GP (field=gp) with 0.5×, 1× and 2× the prior's length scale (3.669 m), ipp on
# the tank, TRIALS trials per cell (default 30, the issue's design); then the figures, the learned values over
# time (analysis.beyond learn) and the claims report (learned < fixed in RMSE and NLL).
# Usage: experiments/learn.sh RESULTS_DIR [TRIALS] [extra Hydra overrides]
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:?usage: experiments/learn.sh RESULTS_DIR [TRIALS] [extra overrides]}
trials=${2:-30}
sweep experiment_name=learn planner=ipp field=gp \
    field.lengthscale=1.8346483338096222,3.6692966676192444,7.338593335238489 prior.learn=false,true \
    trials="$trials" results_dir="$out" "${@:3}"
python -m analysis.figures "$out" --out "$out/_figures"
python -m analysis.beyond learn "$out" --out "$out/_figures"
python -m analysis.claims "$out" --json "$out/_figures/claims.json"
exit $status
