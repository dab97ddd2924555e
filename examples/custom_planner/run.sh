#!/usr/bin/env bash
# The example end to end: ipp, coverage and this folder's planner (nearest_unseen.py) on the pump housing
# (part.stl) with its temperature export (field.csv), then the paired claims and the report.
# Copy this folder anywhere and run:  ./run.sh RESULTS_DIR [more Hydra overrides, e.g. trials=10 n_jobs=1]
# (needs the `ipp` command: pip install ipp, or pip install -e . in the repository). Exit status: 0 done,
# 1 some trial failed (its claims and report are still written), 2 bad input (nothing ran).
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 RESULTS_DIR [Hydra overrides...]" >&2
  exit 2
fi
here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$1"
out=$(cd "$1" && pwd)
cd "$here"  # scene.path and field.path are relative to this folder: the trials' hashes do not depend on where it is
status=0
ipp sweep --plugins "$here" scene=part field=part_heat planner=ipp,coverage,nearest trials=3 \
  results_dir="$out" "${@:2}" || { status=$?; [ "$status" -eq 1 ] || exit "$status"; }
ipp claims "$out" --json "$out/claims.json"
ipp report "$out" --out "$out/_report"
echo "claims: $out/claims.json; report: $out/_report/index.html"
exit "$status"
