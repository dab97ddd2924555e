#!/usr/bin/env bash
# Issue 28: ipp against the rivals the field would pick, and how far each is from the best possible. The paper's
# three planners plus the global (offline, whole-budget) planner and MCTS, on the tank with the mGP prior, TRIALS
# trials each (default 30); then the certified lower bound on Tr(P) (ipp bound: the A-optimal relaxation over the
# library and a denser candidate set, at 30/60/120 s), the figures (the bound as a dashed line, summary rows named
# bound) and the claims (each planner's Tr(P) / bound).
# Usage: experiments/rivals.sh [RESULTS_DIR] [TRIALS] [extra Hydra overrides]
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:-results/rivals}
trials=${2:-30}
sweep experiment_name=rivals planner=ipp,coverage,random,global,mcts trials="$trials" results_dir="$out" "${@:3}"
ipp bound "$out"
ipp figures "$out" --out "$out/_figures"
ipp claims "$out" --json "$out/_figures/claims.json"
exit $status
