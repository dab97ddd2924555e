#!/usr/bin/env bash
# Issue 16: hyperparameters learned in flight. Fixed vs learned (prior.learn=false,true) σ_f² and length scale when
# the truth is a draw of the mesh GP (field=gp) with 0.5×, 2^(−3/8)× ≈ 0.771×, 1×, 2^(3/8)× ≈ 1.297× and 2× the
# prior's length scale (3.669 m), ipp on the tank, TRIALS trials per cell (default 30, the issue's design); then the
# figures, the learned values over time (analysis.beyond learn) and the claims report (learned < fixed in RMSE, NLL).
# The learner's grid is l0·2^(k/4) (l0 the prior's l): 0.5×, 1× and 2× lie on it, 2^(∓3/8)× midway between two of
# its values (issue 24 item 5), so the result does not rest on the truth lying on the grid.
# Usage: experiments/learn.sh RESULTS_DIR [TRIALS] [extra Hydra overrides]
#   LEARN_TRUTHS=<comma list of field.lengthscale values> runs only those cells (default: all five).
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:?usage: experiments/learn.sh RESULTS_DIR [TRIALS] [extra overrides]}
trials=${2:-30}
# l0 · (0.5, 2^(−3/8), 1, 2^(3/8), 2), l0 = exp(1.3) = 3.6692966676192444 m (ipp.priors.LENGTHSCALE)
truths=${LEARN_TRUTHS:-1.8346483338096222,2.8294145212178408,3.6692966676192444,4.758489056317774,7.338593335238489}
sweep experiment_name=learn planner=ipp field=gp field.lengthscale="$truths" prior.learn=false,true \
    trials="$trials" results_dir="$out" "${@:3}"
ipp figures "$out" --out "$out/_figures"
ipp beyond learn "$out" --out "$out/_figures"
ipp claims "$out" --json "$out/_figures/claims.json"
exit $status
