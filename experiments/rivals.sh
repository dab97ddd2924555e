#!/usr/bin/env bash
# Issue 28: ipp against the rivals the field would pick, and how far each is from the best possible. The paper's
# three planners plus the global (offline, whole-budget) planner and MCTS, TRIALS trials each (default 30), on the
# tank (120 s) and on the airliner (240 s), mGP prior; in each folder then the certified lower bound on Tr(P)
# (ipp bound: the A-optimal relaxation over the library and a denser candidate set), the figures (the bound as a
# dashed line, summary rows named bound) and the claims (ipp against each rival, paired; each planner's
# Tr(P) / bound). It may span sessions: a rerun resumes.
# Usage: experiments/rivals.sh [RESULTS_DIR] [TRIALS] [SCENES] [extra Hydra overrides]
#   SCENES default "cylinder airliner"
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:-results/rivals}
trials=${2:-30}
scenes=${3:-cylinder airliner}
for scene in $scenes; do
    case $scene in
        airliner) budget=240; times="60 120 240" ;;
        *) budget=120; times="30 60 120" ;;
    esac
    dir="$out/$scene"
    sweep experiment_name=rivals scene="$scene" budget="$budget" planner=ipp,coverage,random,global,mcts \
        trials="$trials" results_dir="$dir" "${@:4}"
    # shellcheck disable=SC2086  # $times: one argument per time
    ipp bound "$dir" --times $times
    ipp figures "$dir" --out "$dir/_figures" --times $times
    ipp claims "$dir" --json "$dir/_figures/claims.json"
done
exit $status
