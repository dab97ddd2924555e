#!/usr/bin/env bash
# Issue 16: a fleet sharing one map. 1, 2 and 3 UAVs (fleet.size) on each scene, with the same budget B per UAV
# (B = 120 s on the tank, 240 s on the airliner) and with the same total flight time (B/N each), TRIALS trials
# per cell (default 30, the issue's design); then the figures, the fleet table (analysis.beyond fleet) and the
# claims report (does N UAVs with B/N each beat one with B? N with B each one with B?).
# Usage: experiments/fleet.sh RESULTS_DIR [TRIALS] [SCENES] [PLANNERS] [extra Hydra overrides]
#   SCENES   default "cylinder airliner"; PLANNERS default "ipp,coverage,random"
#   PER_UAV_TRIALS (environment) trials of the same-budget-per-UAV arm, default TRIALS: its N = 3 cells fly 3× the
#   images of the others and cost about 8× the N = 1 cell, so a shorter run can give that arm fewer trials
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:?usage: experiments/fleet.sh RESULTS_DIR [TRIALS] [SCENES] [PLANNERS] [extra overrides]}
trials=${2:-30}
per_uav_trials=${PER_UAV_TRIALS:-$trials}
scenes=${3:-cylinder airliner}
planners=${4:-ipp,coverage,random}
for scene in $scenes; do
    case $scene in
        cylinder) budget=120 ;;
        airliner) budget=240 ;;
        *) budget=120 ;;
    esac
    dir="$out/$scene"
    # the same total flight time first (the cheaper half, and the issue's question): N = 1 with B, N = 2, 3 with B/N
    for n in 1 2 3; do
        sweep experiment_name=fleet scene="$scene" planner="$planners" fleet.size=$n \
            budget="$(python -c "print($budget / $n)")" trials="$trials" results_dir="$dir" "${@:5}"
    done
    # the same budget per UAV: N = 2, 3 with B each (N = 1 with B is the run above)
    sweep experiment_name=fleet scene="$scene" planner="$planners" fleet.size=2,3 budget="$budget" \
        trials="$per_uav_trials" results_dir="$dir" "${@:5}"
    ipp figures "$dir" --out "$dir/_figures"
    ipp beyond fleet "$dir" --out "$dir/_figures"
    ipp claims "$dir" --json "$dir/_figures/claims.json"
done
exit $status
