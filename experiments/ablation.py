"""Driver of `experiments/ablation.sh RESULTS_DIR [overrides] [--dry-run]`: one `python -m ipp.sweep` per
configuration of the ablation (`analysis.ablation.plan`: the bases protocol=authors and protocol=paper, then each
difference of `ipp.protocol.switches()` switched to the other protocol's value, one at a time).

Every sweep is a subprocess, so each gets the sweep's own pre-flight and launcher; all write into RESULTS_DIR under
one experiment name, so a rerun (or a configuration equal to one already run) resumes from the trial files whose
config hash matches. A sweep with failed trials (exit 1) does not stop the others; bad input (exit 2) stops the
ablation, as it would fail the same way for every configuration. `--dry-run` prints the commands and runs nothing.
"""

from __future__ import annotations

import shlex
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

from ipp_analysis import ablation  # the installed analysis (works from any folder)


def protocol_switches() -> list:
    """(override key, paper value, authors value) of every setting where the two protocols differ."""
    from ipp.protocol import switches

    return list(switches())


def commands(results_dir: str, extra: Sequence[str], switches: Sequence) -> tuple[list[ablation.Run], list[list[str]],
                                                                              list[str], list]:
    """The runs, their sweep commands, the switch keys left out (equal in both protocols) and the switches."""
    checked, equal = ablation.check_switches(switches)
    runs = ablation.plan(checked)
    cmds = [[sys.executable, "-m", "ipp.sweep", *ablation.sweep_overrides(run, results_dir, extra, checked)]
            for run in runs]
    return runs, cmds, equal, checked


def main(argv: Sequence[str] | None = None, switches: Callable[[], list] = protocol_switches) -> int:
    """Exit 0 when every sweep succeeded, 1 when some had failed trials, 2 on bad input."""
    argv = list(sys.argv[1:] if argv is None else argv)
    dry = "--dry-run" in argv
    args = [a for a in argv if a != "--dry-run"]
    if not args or args[0].startswith("-") or "=" in args[0]:
        print("error: usage: experiments/ablation.sh RESULTS_DIR [key=value overrides] [--dry-run]", file=sys.stderr)
        return 2
    results_dir, extra = args[0], args[1:]
    try:
        found = switches()
    except ImportError as err:  # ipp.protocol is the one list of the differences: nothing to ablate without it
        print(f"error: the protocol switches (ipp.protocol.switches) are not available: {err}", file=sys.stderr)
        return 2
    try:
        runs, cmds, equal, checked = commands(results_dir, extra, found)
    except ablation.InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for key in equal:
        print(f"[ablation] {key}: equal in both protocols, not switched")
    print(f"[ablation] {len(runs)} configurations ({len(checked)} switches × 2 + 2 bases) into {results_dir}")
    if dry:
        for run, cmd in zip(runs, cmds, strict=True):
            print(f"# {run.label}\n{shlex.join(cmd)}")
        return 0
    ablation.write_manifest(results_dir, checked, equal, extra)
    started, failed = time.perf_counter(), []
    for k, (run, cmd) in enumerate(zip(runs, cmds, strict=True), start=1):
        print(f"[ablation] {k}/{len(runs)} {run.label}: {shlex.join(cmd)}", flush=True)
        code = subprocess.run(cmd, check=False).returncode
        if code == 2:
            print(f"error: {run.label}: the sweep refused its input (exit 2); ablation stopped", file=sys.stderr)
            return 2
        if code != 0:
            failed.append(f"{run.label} (exit {code})")
    wall = time.perf_counter() - started
    print(f"[ablation] {len(runs)} sweeps in {wall / 60:.1f} min wall time; table: "
          f"ipp ablation table {shlex.quote(results_dir)}", flush=True)
    if failed:
        print(f"[ablation] {len(failed)} sweeps had failed trials: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
