#!/usr/bin/env bash
# Ablation of every difference between the paper's protocol and the authors' (issue 13 item 3): the bases
# protocol=authors and protocol=paper, then each difference (ipp.protocol.switches()) switched to the other
# protocol's value one at a time; ipp, coverage and random on the tank, mGP, 30 trials each, all into RESULTS_DIR
# (equal configurations reuse their trials), then the table (RESULTS_DIR/ablation.md).
# Usage: experiments/ablation.sh RESULTS_DIR [extra Hydra overrides, e.g. trials=10] [--dry-run]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
out=${1:?usage: experiments/ablation.sh RESULTS_DIR [overrides] [--dry-run]}
export PYTHONPATH="$here/..${PYTHONPATH:+:$PYTHONPATH}"  # the driver imports analysis/ (not installed)
source "$here/sweep.sh"
# Some trials failed (status 1): the table still shows the others, with their n; the status stays 1.
allow_failed_trials python "$here/ablation.py" "$@"
for arg in "$@"; do [[ $arg == --dry-run ]] && exit "$status"; done
ipp ablation table "$out" --out "$out/ablation.md"
exit "$status"
