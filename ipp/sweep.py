"""Hydra entry point: ``python -m ipp.sweep planner=ipp,coverage,random`` (multirun by default; ``ipp sweep``).

Each Hydra job is one trial (:func:`ipp.trial.run_trial`): compose scene, field, prior, camera and planner from
``conf/``, fly the mission, write one Parquet file (:mod:`ipp.records`). Rerunning a sweep resumes it; a trial that
raises is recorded in ``_failed/`` and the sweep goes on, exiting non-zero at the end with a summary
(:mod:`ipp.progress`). Each trial records its configuration and hash (:mod:`ipp.config`) and its provenance
(:mod:`ipp.provenance`: code version, packages, numeric environment).

Before any job runs, :func:`ipp.preflight.preflight` checks every distinct combination of the sweep. Bad
input stops the command there, with nothing written, one line on stderr (``error: budget=-5.0, expected a
positive flight time in s``) and exit status 2; HYDRA_FULL_ERROR=1 adds the traceback.

Exit status: 0 every trial complete; 1 some trial failed (recorded in ``_failed/``) or an internal error;
2 bad input (nothing ran, nothing written).
"""

from __future__ import annotations

import os
import shlex
import sys
import time

import hydra
from hydra.errors import HydraException
from omegaconf import DictConfig
from omegaconf.errors import OmegaConfBaseException
from threadpoolctl import threadpool_limits

from ipp import plugins, registry
from ipp.cache import one_off_seconds
from ipp.config import (
    HASH_EXCLUDED,
    INPUT_DIGESTS,
    NOT_SETTINGS,
    STEM_PARTS,
    SWEEP_KEYS,
    aliases,
    component,
    config_hash,
    input_files,
    recorded_config,
    trial_stem,
)
from ipp.preflight import abort
from ipp.progress import EXIT_FAILED, PROGRESS_ENV, report_progress
from ipp.provenance import COMMAND_ENV, PACKAGES, code_version, source_hash
from ipp.trial import STATUSES, STREAMS, Outcome, _call, build_world, mission_settings, run_trial, trial_streams

__all__ = ["main", "run_trial",  # this module's, then the names scripts imported from here before issue 25's split
           "HASH_EXCLUDED", "INPUT_DIGESTS", "NOT_SETTINGS", "STEM_PARTS", "SWEEP_KEYS", "component", "config_hash",
           "input_files", "recorded_config", "trial_stem", "EXIT_FAILED", "PROGRESS_ENV", "PACKAGES", "code_version",
           "source_hash", "STATUSES", "STREAMS", "Outcome", "_call", "build_world", "mission_settings",
           "trial_streams"]


@hydra.main(config_path="pkg://ipp.conf", config_name="config", version_base="1.3")
def _app(cfg: DictConfig) -> str:
    started, one_off = time.perf_counter(), one_off_seconds()
    with threadpool_limits(limits=1):  # one BLAS thread per job, also when jobs run in the main process
        outcome = run_trial(cfg)
    report_progress(outcome, time.perf_counter() - started, one_off_seconds() - one_off)
    return outcome.status


def _compose_or_abort(overrides: list[str], multirun: bool) -> None:
    """Compose the command line's configuration as Hydra's app will (same overrides, same run mode), with
    Hydra's public config-loader API; a Hydra or OmegaConf error here is bad input: one line, exit 2."""
    from hydra import initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    try:
        with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
            loader = GlobalHydra.instance().config_loader()
            # the run mode as Hydra picks it: --multirun, else the composed hydra.mode (ours: MULTIRUN)
            cfg = loader.load_configuration("config", list(overrides), run_mode=RunMode.MULTIRUN,
                                            validate_sweep_overrides=False)
            mode = RunMode.MULTIRUN if multirun or cfg.hydra.mode == RunMode.MULTIRUN else RunMode.RUN
            loader.load_configuration("config", list(overrides), run_mode=mode)  # with the mode's own checks
    except (HydraException, OmegaConfBaseException) as error:
        abort(error)


def command_line(argv: list[str]) -> str:
    """The sweep's command line as the user typed it, shell-quoted: ``ipp sweep ...`` (the ``ipp`` command sets
    ``argv[0]`` so) or ``python -m ipp.sweep ...``."""
    program = argv[0] if argv and argv[0].startswith("ipp ") else "python -m ipp.sweep"
    return " ".join([program, *map(shlex.quote, argv[1:])])


def main() -> None:
    """``python -m ipp.sweep``: the Hydra app, with bad input reported as one line and exit status 2.

    Hydra composes the configuration (an unknown ``planner=foo``, an unknown key, a malformed override)
    before any callback runs and reports its errors in several lines with status 1. So the command line is
    composed here first, as the app will compose it (:func:`_compose_or_abort`, public API only): an error
    there is bad input, one line and exit 2 (HYDRA_FULL_ERROR=1 adds the traceback). The app then checks
    every combination of the sweep (the :class:`SweepProgress` callback) before any job runs; errors after
    that keep Hydra's own reporting. With Hydra's own flags other than -m/--multirun (--help, --cfg,
    --config-dir, ...) Hydra does all the reporting.
    """
    os.environ[COMMAND_ENV] = command_line(sys.argv)  # recorded by every trial (ipp.provenance)
    try:
        folders = plugins.activate_from_env()  # IPP_PLUGINS: the user's modules importable, here and in workers
        sys.argv[1:] = plugins.with_searchpath(sys.argv[1:], folders)  # and their configs on Hydra's search path
    except plugins.PluginError as error:
        abort(error)
    registry.register(folders)  # the registries with the plug-ins' options (planners.mine.KEY)
    sys.argv[1:], notes = aliases(sys.argv[1:])
    for note in dict.fromkeys(notes):
        print(f"[ipp] note: {note}", file=sys.stderr, flush=True)
    arguments = sys.argv[1:]
    flags = [argument for argument in arguments if argument.startswith("-")]
    if all(flag in ("-m", "--multirun") for flag in flags):
        _compose_or_abort([argument for argument in arguments if not argument.startswith("-")], bool(flags))
    _app()


if __name__ == "__main__":
    main()
