"""The sweep's progress: one live line while it runs, a summary at the end, and the exit status.

:class:`SweepProgress` (a Hydra callback, conf/config.yaml) checks the whole sweep's input before any job runs
(:func:`ipp.preflight.preflight`; bad input: one line, exit 2), counts its jobs and writes ``progress.json`` in
the sweep folder; each finished job appends one line to ``progress.log`` (:func:`report_progress`) and redraws
the progress line (trials done and failed, fallbacks, elapsed time, the ETA without one-off precomputations).
At the end it prints the summary and makes the command exit with :data:`EXIT_FAILED` when a trial failed.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

from ipp import records
from ipp.cache import available_cpus
from ipp.preflight import InputError, abort, preflight
from ipp.trial import STATUSES, Outcome

PROGRESS_ENV = "IPP_SWEEP_PROGRESS"
EXIT_FAILED = 1  # some trial failed (see results_dir/_failed/), or an internal error
STALE_NOTE = ("{n} complete trials are from another code version (ipp source changed since they ran): kept; "
              "rerun_stale=true reruns them")



OLDER_NOTE = ("{n} trials in results_dir were recorded before the typed config of issue 25 changed every config "
              "hash: they are not reused (their configurations run again beside them); move them to another "
              "folder to keep one copy of each trial")


def older_schema_trials(results_dir: Path) -> int:
    """How many trial files in ``results_dir`` carry no ``config_schema`` (:data:`ipp.config.CONFIG_SCHEMA`):
    recorded before the hashes changed, so a sweep cannot recognise them as its own (only the schema footer of
    each file is read)."""
    if not results_dir.is_dir():
        return 0
    count = 0
    for path in results_dir.glob("*.parquet"):
        try:
            count += "config_schema" not in records.read_metadata(path)
        except (OSError, ValueError, KeyError, TypeError):  # a damaged or foreign file: the trial reruns anyway
            continue
    return count


def _workers(config: DictConfig) -> str:
    """How the jobs run, for the first line: joblib's worker count, else the launcher's name."""
    launcher = config.hydra.launcher
    if "n_jobs" in launcher:
        return f"{launcher.n_jobs} workers" if int(launcher.n_jobs) > 0 else "all CPUs"
    name = config.hydra.runtime.choices.get("hydra/launcher", "the configured launcher")
    limit = f", at most {launcher.array_parallelism} at a time" if "array_parallelism" in launcher else ""
    return f"{name} ({str(launcher._target_).rsplit('.', 1)[-1]}{limit})"


def _format_duration(seconds: float) -> str:
    minutes, seconds = divmod(int(round(seconds)), 60)
    return f"{minutes}m{seconds:02d}s" if minutes else f"{seconds}s"


def _parallel(config: DictConfig) -> int:
    """How many jobs run at once, for the ETA: joblib's ``n_jobs`` (≤ 0: all CPUs), a submitit launcher's
    ``array_parallelism``, else 1."""
    launcher = config.hydra.launcher
    if "n_jobs" in launcher:
        return int(launcher.n_jobs) if int(launcher.n_jobs) > 0 else available_cpus()
    return int(launcher.array_parallelism) if "array_parallelism" in launcher else 1


def _log_lines(log: Path) -> list[list[str]]:
    """``progress.log``: one ``status fallbacks [seconds one_off_seconds]`` line per finished job."""
    if not log.exists():
        return []
    return [line.split() for line in log.read_text().splitlines() if line.strip()]


def _outcomes(log: Path) -> list[Outcome]:
    """The jobs' outcomes so far, one line each in ``progress.log``."""
    return [Outcome(fields[0], int(fields[1])) for fields in _log_lines(log)]


def _warm_seconds(log: Path) -> list[float]:
    """Per trial that ran: its wall time minus the time it spent in one-off precomputations (computing a cache
    entry or waiting for another process computing it: :func:`ipp.cache.one_off_seconds`)."""
    return [max(0.0, float(fields[2]) - float(fields[3])) for fields in _log_lines(log)
            if len(fields) >= 4 and fields[0] in ("ok", "rerun", "failed")]


def _eta(state: dict, log: Path, done: int) -> str:
    """Remaining jobs × the median warm trial time (one-offs excluded) / jobs at a time; unknown until a trial
    ran."""
    warm = _warm_seconds(log)
    if not warm:
        return "ETA after the first trial"
    remaining = max(0, state["total"] - done)
    return f"ETA {_format_duration(remaining * float(np.median(warm)) / max(1, int(state.get('workers', 1))))}"


def _fallback_text(outcomes: list[Outcome]) -> str:
    total, trials = sum(o.fallbacks for o in outcomes), sum(o.fallbacks > 0 for o in outcomes)
    return f"{total} fallbacks in {trials} trials" if total else "0 fallbacks"


def _progress_line(state_file: Path) -> str:
    """The sweep's one progress line: trials done and failed, fallbacks, elapsed time and the ETA, which leaves
    out the one-off precomputations (:func:`_eta`)."""
    state = json.loads(state_file.read_text())
    log = state_file.parent / "progress.log"
    outcomes = _outcomes(log)
    done, failed = len(outcomes), sum(o.status == "failed" for o in outcomes)
    elapsed = time.time() - state["started"]
    return (f"[ipp] {done}/{state['total']} trials done, {failed} failed, {_fallback_text(outcomes)}, "
            f"elapsed {_format_duration(elapsed)}, {_eta(state, log, done)}")


def _show(line: str) -> None:
    """The live progress line: redrawn in place on a terminal (carriage return, no newline), one line per
    update otherwise (a log file, a pipe, a SLURM job's output)."""
    if sys.stdout.isatty():
        print(f"\r\033[K{line}", end="", flush=True)
    else:
        print(line, flush=True)


def show_progress(workers: int | None = None) -> None:
    """Show the current progress line of the sweep named by ``$IPP_SWEEP_PROGRESS`` (nothing outside a sweep),
    for a launcher whose jobs run elsewhere (a cluster: their lines print in the workers' output). ``workers``:
    how many jobs run at once, written to ``progress.json`` first, so the ETA divides by it."""
    state = os.environ.get(PROGRESS_ENV)
    if not state:
        return
    state = Path(state)
    if workers is not None:
        data = json.loads(state.read_text())
        data["workers"] = int(workers)
        records.write_failure(state, data)  # the atomic JSON writer
    _show(_progress_line(state))


def report_progress(outcome: Outcome, seconds: float | None = None, one_off: float = 0.0) -> None:
    """Record a finished job (its outcome; its wall time ``seconds`` and the ``one_off`` seconds of it spent in
    one-off precomputations, for the ETA) and show the progress line."""
    state = os.environ.get(PROGRESS_ENV)
    if not state:  # a single run (hydra.mode=RUN): say here what the summary would
        if outcome.status == "stale":
            print(f"[ipp] {STALE_NOTE.format(n=1)}", flush=True)
        return
    timing = f" {seconds:.3f} {one_off:.3f}" if seconds is not None else ""
    with open(Path(state).parent / "progress.log", "a") as log:  # one short append per job: atomic
        log.write(f"{outcome.status} {outcome.fallbacks}{timing}\n")
    _show(_progress_line(Path(state)))


class SweepLog(logging.FileHandler):
    """Hydra's own log (the launcher's per-job listing) as a file in the sweep folder (conf/hydra/hydra_logging/
    ipp.yaml): the folder is made on the first record, as Hydra composes the path before it exists."""

    def __init__(self, filename: str, mode: str = "a", encoding: str | None = "utf-8"):
        super().__init__(filename, mode, encoding, delay=True)

    def _open(self):
        Path(self.baseFilename).parent.mkdir(parents=True, exist_ok=True)
        return super()._open()


def _checked(config: DictConfig) -> int:
    """:func:`preflight`, with bad input ending the command (exit 2) and a bug in the check itself reported
    as an internal error (exit 1) rather than swallowed by Hydra's callback wrapper."""
    try:
        total = preflight(config)
    except InputError as error:
        abort(error)
    except Exception:
        traceback.print_exc()
        print("[ipp] internal error in the pre-flight check (above); nothing ran", file=sys.stderr, flush=True)
        raise SystemExit(EXIT_FAILED) from None
    return total


class SweepProgress(Callback):
    """Checks the whole sweep's input before any job runs (:func:`preflight`), counts its jobs, prints where
    results went and how to draw the figures at the end, and makes the command exit non-zero when a trial
    failed."""

    def on_run_start(self, config: DictConfig, **kwargs) -> None:  # hydra.mode=RUN: one job, same checks
        _checked(config)

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        total = _checked(config)  # before anything is written under results_dir
        results_dir = Path(config.results_dir).expanduser().absolute()
        removed = sum(records.remove_stale_temporaries(folder) for folder in
                      (results_dir, results_dir / "_aux", results_dir / "_failed") if folder.is_dir())
        if removed:
            print(f"[ipp] removed {removed} temporary files left by an interrupted run", flush=True)
        older = older_schema_trials(results_dir)
        if older:
            print(f"[ipp] note: {OLDER_NOTE.format(n=older)}", file=sys.stderr, flush=True)
        sweep_dir = Path(config.hydra.sweep.dir).absolute()
        sweep_dir.mkdir(parents=True, exist_ok=True)
        state = sweep_dir / "progress.json"
        state.write_text(json.dumps({"total": total, "started": time.time(), "workers": _parallel(config),
                                     "host": socket.gethostname()}))
        (sweep_dir / "progress.log").write_text("")
        os.environ[PROGRESS_ENV] = str(state)  # inherited by joblib's workers and submitit's (local, sbatch) jobs
        print(f"[ipp] sweep of {total} trials on {_workers(config)}", flush=True)

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        state = Path(os.environ.pop(PROGRESS_ENV, Path(config.hydra.sweep.dir) / "progress.json"))
        outcomes = _outcomes(state.parent / "progress.log")
        _finish(state)
        if sys.stdout.isatty():
            print(flush=True)  # end the live progress line
        results_dir = Path(config.results_dir).absolute()
        counts = {name: sum(o.status == name for o in outcomes) for name in STATUSES}
        print(f"[ipp] {len(outcomes)} trials: {counts['ok'] + counts['rerun']} ran, "
              f"{counts['skipped'] + counts['stale']} already complete, {counts['failed']} failed, "
              f"{_fallback_text(outcomes)}; results in {results_dir}", flush=True)
        if counts["stale"]:
            print(f"[ipp] {STALE_NOTE.format(n=counts['stale'])}", flush=True)
        if counts["rerun"]:
            print(f"[ipp] {counts['rerun']} complete trials from another code version ran again (rerun_stale=true)",
                  flush=True)
        print(f"[ipp] figures: python -m analysis.figures {results_dir} --out {results_dir / '_figures'}", flush=True)
        if counts["failed"]:
            print(f"[ipp] failed trials and their tracebacks: {results_dir / '_failed'}", file=sys.stderr)
            sys.exit(EXIT_FAILED)


def _finish(state: Path) -> None:
    """Add the sweep's end time and its one-off seconds (summed over jobs) to ``progress.json`` (the report's
    run metadata)."""
    try:
        data = json.loads(state.read_text())
    except (OSError, ValueError):
        return
    data["finished"] = time.time()
    data["one_off_s"] = sum(float(f[3]) for f in _log_lines(state.parent / "progress.log") if len(f) >= 4)
    records.write_failure(state, data)  # the atomic JSON writer


