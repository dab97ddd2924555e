#!/usr/bin/env bash
# Issue 14: ipp vs coverage vs random on a 100k-facet airliner with the low-rank map (map=lowrank,
# prior=lbmatern, planning on the patch proxy: map.planning=proxy), 10 trials each, 120 s budget (the issue's
# trial target). Prints its wall time.
# Usage: experiments/large_mesh.sh [RESULTS_DIR] [extra Hydra overrides, e.g. trials=3 scene.facets=50000]
# Run it alone (flock /tmp/coord/heavy.lock ... on a shared machine): two workers, each a 100k-facet world.
set -euo pipefail
source "$(dirname "$0")/sweep.sh"
out=${1:-results/large_mesh}
started=$(date +%s)
sweep scene=airliner scene.facets=100000 map=lowrank map.planning=proxy prior=lbmatern \
  planner=ipp,coverage,random \
  trials=10 budget=120 experiment_name=large_mesh results_dir="$out" "${@:2}"
swept=$(date +%s)
ipp figures "$out" --out "$out/_figures" --times 30 60 120
ipp claims "$out" --times 30 60 120 --json "$out/_figures/claims.json"  # what ipp docs-results reads
echo "large_mesh: sweep $((swept - started)) s, figures $(( $(date +%s) - swept )) s, wall $(( $(date +%s) - started )) s"
exit $status
