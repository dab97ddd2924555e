"""Hydra entry point: ``python -m ipp.sweep planner=ipp,coverage,random`` (multirun by default).

Each Hydra job is one trial: compose scene, field, prior, camera and planner from ``conf/``, fly the
mission, write one Parquet file (``ipp.records``). A trial already complete under the same configuration
is skipped, so rerunning a sweep resumes it; a trial that raises is recorded in ``_failed/`` and the sweep
goes on, exiting non-zero at the end with a summary.

Before any job runs, :func:`preflight` composes every distinct combination of the sweep and builds its
cheap parts (camera, planner, trajectory limits, scene, field; budget, trials, seed; results and cache
folders writable). Bad input stops the command there, with nothing written, one line on stderr
(``error: budget=-5.0, expected a positive flight time in s``) and exit status 2; HYDRA_FULL_ERROR=1 adds
the traceback.

Exit status: 0 every trial complete; 1 some trial failed (recorded in ``_failed/``) or an internal error;
2 bad input (nothing ran, nothing written).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import traceback
import warnings
from importlib import metadata
from pathlib import Path
from unittest import mock

import hydra
import numpy as np
import scipy.linalg as sla
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, InstantiationException, MissingConfigException, OverrideParseException
from hydra.experimental.callback import Callback
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException
from threadpoolctl import threadpool_limits

from ipp import checks, records
from ipp.cache import cache_dir, kill_point

STREAMS = ("field", "prior", "noise", "planner")
"""Named random streams of a trial, spawned from SeedSequence([seed, trial]): every planner and prior sees
the same field and measurement noise in trial i (common random numbers)."""

HASH_EXCLUDED = ("trial", "trials", "results_dir", "cache_dir", "n_jobs")  # which and where, not what
PACKAGES = ("ipp", "numpy", "scipy", "trimesh", "embreex", "pygeodesic", "cma", "hydra-core", "pandas",
            "pyarrow", "joblib")
PROGRESS_ENV = "IPP_SWEEP_PROGRESS"
EXIT_FAILED = 1  # some trial failed (see results_dir/_failed/), or an internal error
EXIT_BAD_INPUT = 2  # bad input found before any job ran; nothing was written
PSD_TOLERANCE = 1e-9  # the final covariance's min eigenvalue must stay >= -PSD_TOLERANCE × trace


def trial_streams(seed: int, trial: int) -> dict[str, np.random.Generator]:
    """The trial's named generators (:data:`STREAMS`), independent of planner and prior."""
    children = np.random.SeedSequence([int(seed), int(trial)]).spawn(len(STREAMS))
    return {name: np.random.default_rng(child) for name, child in zip(STREAMS, children, strict=True)}


def config_hash(cfg: DictConfig) -> str:
    """SHA-256 of the resolved configuration without the trial index and where things are written."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    for key in HASH_EXCLUDED:
        plain.pop(key, None)
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()


def _choices() -> dict[str, str]:
    """The config-group options of this job (``planner=...`` etc.); outside Hydra, the targets' names."""
    try:
        return dict(HydraConfig.get().runtime.choices)
    except ValueError:
        return {}


def _labels(cfg: DictConfig, scene_name: str, digest: str) -> dict:
    choices = _choices()
    target = {group: str(cfg[group]["_target_"]).rsplit(".", 1)[-1] for group in ("field", "prior", "planner")}
    return {"experiment": cfg.experiment_name, "scene": scene_name,
            **{group: choices.get(group, target[group]) for group in ("field", "prior", "planner")},
            "trial": int(cfg.trial), "seed": int(cfg.seed), "config_hash": digest}


def trial_stem(cfg: DictConfig, digest: str) -> str:
    """File name of a trial: readable labels plus the configuration hash (so changed settings rerun)."""
    choices = _choices()
    parts = [cfg.experiment_name, choices.get("scene", "scene"), choices.get("field", "field"),
             choices.get("prior", "prior"), choices.get("planner", "planner")]
    return "-".join(parts) + f"-seed{int(cfg.seed)}-trial{int(cfg.trial):03d}-{digest[:10]}"


def _git_sha() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _versions() -> dict[str, str]:
    found = {}
    for package in PACKAGES:
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            found[package] = "missing"
    return found


def _call(node: DictConfig, stream: np.random.Generator, **objects):
    """Build ``node``'s target with live objects (a Scene, a generator) that must not pass through
    OmegaConf; a config that declares ``seed: null`` or ``rng: null`` gets the trial's stream there."""
    streams = {key: stream for key in ("seed", "rng") if key in node}
    return instantiate(node, _partial_=True)(**objects, **streams)


def build_world(cfg: DictConfig, scene):
    from ipp.planners import World
    from ipp.trajectory import Limits

    t = cfg.trajectory
    limits = Limits(v_max=t.v_max, a_max=t.a_max, yaw_rate_max=math.radians(t.yaw_rate_max_deg))
    library = {"spacing": cfg.library.spacing, "band": tuple(cfg.library.band), "n_yaws": cfg.library.n_yaws}
    return World.build(scene, instantiate(cfg.sensor), cache=cfg.cache_dir, library=library,
                       yaw_spacing=cfg.library.yaw_spacing, limits=limits,
                       coefficients=t.coefficients, derivative=t.derivative, time_rule=t.time_rule,
                       enforce_limits=t.enforce_limits)


def _covariance_health(cov: np.ndarray) -> dict:
    """Symmetry error of the final covariance and whether it is symmetric PSD within ``PSD_TOLERANCE × trace``
    (``covariance_ok``; a trial whose map is not is flagged, not hidden).

    PSD is decided by a Cholesky factorisation of ``P + bound·I`` (it succeeds iff every eigenvalue exceeds
    −bound; a sixth of the cost of all eigenvalues). Only a failing map pays for ``final_min_eigenvalue``, the
    diagnostic; a healthy one records None there.
    """
    symmetry = float(np.abs(cov - cov.T).max())
    trace = float(np.trace(cov))
    bound = PSD_TOLERANCE * max(abs(trace), np.finfo(float).tiny)
    finite = bool(np.isfinite(cov).all())
    shifted = cov.copy()  # one F×F temporary, factorised in place
    shifted.flat[:: len(cov) + 1] += bound
    try:
        sla.cholesky(shifted, lower=True, overwrite_a=True, check_finite=False)
        positive = finite
    except np.linalg.LinAlgError:
        positive = False
    smallest = None if positive else (float(np.linalg.eigvalsh(cov)[0]) if finite else math.nan)
    return {"final_symmetry_error": symmetry, "final_min_eigenvalue": smallest, "final_trace": trace,
            "covariance_ok": bool(symmetry <= bound and positive)}


def _write_aux(results_dir: Path, stem: str, scene, truth, result) -> None:
    import pandas as pd

    aux = results_dir / "_aux"
    scene_file = aux / f"scene-{scene.key}.parquet"
    if not scene_file.exists():
        records.write_table(scene_file, records.scene_table(scene.vertices, scene.faces, scene.mapped),
                            {"name": scene.name, "scene_key": scene.key})
    maps = {"facet": np.arange(scene.n_facets, dtype=np.int64), "truth": truth}
    for label, (_, mean, variance) in result.snapshots.items():
        maps[f"mean_{label}"], maps[f"var_{label}"] = mean, variance
    times = {label: snapshot[0] for label, snapshot in result.snapshots.items()}
    records.write_table(aux / f"{stem}.maps.parquet", pd.DataFrame(maps), {"times": times,
                                                                         "scene_key": scene.key})
    path = pd.DataFrame(result.path, columns=["t", "x", "y", "z", "yaw"])
    records.write_table(aux / f"{stem}.path.parquet", path, {})


def run_trial(cfg: DictConfig) -> str:
    """One trial of the sweep: returns ``"skipped"``, ``"ok"`` or ``"failed"``."""
    from ipp.mission import run_mission

    results_dir = Path(cfg.results_dir).expanduser().absolute()
    digest = config_hash(cfg)
    stem = trial_stem(cfg, digest)
    target = results_dir / f"{stem}.parquet"
    failure = results_dir / "_failed" / f"{stem}.json"
    if records.is_complete(target):
        failure.unlink(missing_ok=True)  # a run killed between the two steps below left it behind
        return "skipped"
    started = time.perf_counter()
    streams = trial_streams(cfg.seed, cfg.trial)
    try:
        scene = instantiate(cfg.scene)
        truth = _call(cfg.field, streams["field"], scene=scene)
        prior = _call(cfg.prior, streams["prior"], scene=scene, cache=cfg.cache_dir)
        world = build_world(cfg, scene)
        planner = instantiate(cfg.planner)
        result = run_mission(world, planner, prior, truth, float(cfg.budget), streams["noise"], streams["planner"])
        kill_point("trial", stem)
        health = _covariance_health(result.final_map.cov)
        if not health["covariance_ok"]:
            print(f"[ipp] warning: trial {stem}: final covariance not symmetric PSD (symmetry error "
                  f"{health['final_symmetry_error']:.3g}, min eigenvalue {health['final_min_eigenvalue']}, "
                  f"trace {health['final_trace']:.3g}); recorded as covariance_ok=false", file=sys.stderr)
        table = records.trial_table(result.records, _labels(cfg, scene.name, digest))
        meta = {"config": OmegaConf.to_container(cfg, resolve=True), "config_hash": digest, "git_sha": _git_sha(),
                "versions": _versions(), "prior_min_eigenvalue": prior.min_eigenvalue,
                "prior_correction": prior.correction, "status": "ok", "budget": float(cfg.budget),
                "unobservable_facets": getattr(planner, "unobservable", None), "planner_notes": result.planner_notes,
                **health, "wall_s": time.perf_counter() - started}
        _write_aux(results_dir, stem, scene, truth, result)
        records.write_table(target, table, meta)  # last: its presence means the trial is complete
        failure.unlink(missing_ok=True)
        return "ok"
    except Exception as error:  # the sweep goes on; the trial is retried on the next run
        records.write_failure(failure, {
            "status": "failed", "error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc(),
            "config": OmegaConf.to_container(cfg, resolve=True), "wall_s": time.perf_counter() - started})
        print(f"[ipp] trial {stem} failed: {type(error).__name__}: {error}", file=sys.stderr, flush=True)
        return "failed"


# -- pre-flight: bad input before any job runs -------------------------------------------------------

class InputError(ValueError):
    """Bad input found before any trial ran (a setting, a mesh or field file, a folder): the message is one
    line naming the value and what was expected. The command prints ``error: <message>`` and exits with
    :data:`EXIT_BAD_INPUT`, having written nothing."""


_PREFLIGHT_PASSED = False  # set in the main process once every combination checked out: jobs may start


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _describe(error: BaseException, label: str = "") -> str:
    """One line for the user from a Hydra, OmegaConf or validation error; ``label`` names the config group
    being built, for errors whose message does not say (a ValueError's message always does)."""
    if isinstance(error, MissingConfigException) and error.options and error.missing_cfg_file:
        group, _, name = str(error.missing_cfg_file).rpartition("/")
        return f"{group}={name}, expected one of {', '.join(sorted(error.options))}"
    if isinstance(error, MissingMandatoryValue):
        return _unset(getattr(error, "full_key", None) or label)
    if isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    if isinstance(error, ValueError):
        return _one_line(error)
    if isinstance(error, OverrideParseException):
        return (f"cannot parse the override {error.override!r}: {_one_line(error.message).split('; See ')[0]}; "
                "expected key=value (https://hydra.cc/docs/advanced/override_grammar/basic)")
    text = _one_line(error)
    if text.startswith("Could not override '"):  # `foo=1`: no such key
        key = text.split("'")[1]
        return f"{key}: no such setting, expected a key of ipp/conf (to add a new key, write +{key}=...)"
    if isinstance(error, OmegaConfBaseException):
        text = text.split("; full_key:")[0]
        label = getattr(error, "full_key", None) or label
    return f"{label}: {text}" if label and label != "settings" else text


HINTS = {"scene.path": "a mesh file (STL/OBJ/PLY)", "field.path": "a CSV file with header x,y,z,value"}


def _unset(key: str) -> str:
    return f"{key} is not set, expected {HINTS.get(key, 'a value')}: add {key}=... to the command"


def _abort(error: BaseException, label: str = "") -> None:
    """Report bad input as ``error: ...`` (after the traceback if HYDRA_FULL_ERROR=1) and exit with 2."""
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        traceback.print_exception(error)
    message = str(error) if isinstance(error, InputError) else _describe(error, label)
    print(f"error: {_one_line(message)}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_BAD_INPUT)  # a BaseException: passes Hydra's callback and error wrappers


def _job_overrides(config: DictConfig, loader=None) -> list[list[str]]:
    """The override list of every job Hydra's basic sweeper will launch (sweeper params + command line)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    params = [f"{key}={value}" for key, value in (config.hydra.sweeper.params or {}).items()]
    overrides = OverridesParser.create(config_loader=loader).parse_overrides(params + list(config.hydra.overrides.task))
    return [job for batch in BasicSweeper.split_arguments(overrides, None) for job in batch]


def _check_writable(label: str, folder) -> Path:
    """``folder`` exists as a writable folder or can be created: probe its nearest existing ancestor with a
    file made and deleted at once (nothing is left behind, nothing is created in ``folder``'s place)."""
    path = Path(folder).expanduser().absolute()
    ancestor = path
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        where = "" if ancestor == path else f": {str(ancestor)!r} is a file"
        raise InputError(f"{label}={str(path)!r}{where or ' is a file'}, expected a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=ancestor, prefix=".ipp-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise InputError(f"{label}={str(path)!r}, expected a writable folder ({error.strerror} in "
                         f"{str(ancestor)!r})") from None
    return path


def _check_settings(cfg: DictConfig) -> None:
    """Config-level settings of one job (the components validate their own)."""
    try:
        budget = float(cfg.budget) if not isinstance(cfg.budget, bool) else math.nan
    except (TypeError, ValueError):
        budget = math.nan
    if not (math.isfinite(budget) and budget > 0):
        raise InputError(f"budget={checks.show(cfg.budget)}, expected a positive flight time in s")
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise InputError(f"seed={checks.show(cfg.seed)}, expected a non-negative integer")
    n_jobs = cfg.get("n_jobs", 1)
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs == 0:
        raise InputError(f"n_jobs={checks.show(n_jobs)}, expected a positive number of worker processes "
                         "(-1: all CPUs)")
    library = cfg.library
    checks.positive("library.spacing", library.spacing, "m")
    checks.positive("library.yaw_spacing", library.yaw_spacing, "m")
    checks.count("library.n_yaws", library.n_yaws)
    band = list(library.band)
    if len(band) != 2 or not 0 <= checks.real("library.band", band[0]) < checks.real("library.band", band[1]):
        raise InputError(f"library.band={checks.show(band)}, expected [near, far] in m with 0 <= near < far")


def _check_trajectory(cfg: DictConfig) -> None:
    from ipp.trajectory import Limits, Trajectory

    t = cfg.trajectory
    limits = Limits(v_max=t.v_max, a_max=t.a_max,
                    yaw_rate_max=math.radians(checks.positive("trajectory.yaw_rate_max_deg", t.yaw_rate_max_deg,
                                                              "°/s")))
    if not isinstance(t.enforce_limits, bool):
        raise InputError(f"trajectory.enforce_limits={checks.show(t.enforce_limits)}, expected true or false")
    Trajectory.through(np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]), limits, coefficients=t.coefficients,
                       derivative=t.derivative, rule=t.time_rule, enforce_limits=t.enforce_limits)


class _SceneTouched(BaseException):  # not an Exception: no `except Exception` in a prior can swallow it
    pass


class _ProbeScene:
    """Stands in for the scene while a prior checks its settings: the first use of the scene (where the
    expensive part, geodesics and the PSD repair, would begin) stops the call."""

    def __getattr__(self, name):
        raise _SceneTouched


def _check_prior(cfg: DictConfig) -> None:
    """The prior's target and settings: it is called on a stand-in scene, which stops it as soon as it
    would start computing, so the settings it validates up front (variance, lengthscale, trace) are checked
    without the cost. Anything it checks later is checked when a trial builds it."""
    build = instantiate(cfg.prior, _partial_=True)
    streams = {key: None for key in ("seed", "rng") if key in cfg.prior}
    inspect.signature(build).bind(scene=None, cache=cfg.cache_dir, **streams)
    try:
        build(scene=_ProbeScene(), cache=cfg.cache_dir, **streams)
    except _SceneTouched:
        pass


def _check_job(cfg: DictConfig, built: dict) -> None:
    """Build the cheap parts of one job's configuration; ``built`` memoises scenes, fields and folders."""
    label = "?"

    def step(name, make):
        nonlocal label
        label = name
        return make()

    for group in ("scene", "field", "prior", "sensor", "planner"):
        for key in cfg[group]:
            if OmegaConf.is_missing(cfg[group], key):
                raise InputError(_unset(f"{group}.{key}"))
    try:
        step("settings", lambda: _check_settings(cfg))
        step("sensor", lambda: instantiate(cfg.sensor))
        step("trajectory", lambda: _check_trajectory(cfg))
        step("planner", lambda: instantiate(cfg.planner))
        for name, folder in (("results_dir", cfg.results_dir), ("cache_dir", cache_dir(cfg.cache_dir))):
            if ("folder", name, str(folder)) not in built:
                built[("folder", name, str(folder))] = step(name, lambda n=name, f=folder: _check_writable(n, f))
        scene_key = OmegaConf.to_yaml(cfg.scene)
        if ("scene", scene_key) not in built:
            built[("scene", scene_key)] = step("scene", lambda: instantiate(cfg.scene))
        scene = built[("scene", scene_key)]
        step("prior", lambda: _check_prior(cfg))
        field_key = ("field", scene_key, OmegaConf.to_yaml(cfg.field))
        if field_key not in built:
            stream = trial_streams(cfg.seed, 0)["field"]
            built[field_key] = step("field", lambda: _call(cfg.field, stream, scene=scene))
    except InputError:
        raise
    except (ValueError, TypeError, HydraException, OmegaConfBaseException) as error:
        raise InputError(_describe(error, label)) from error


def preflight(config: DictConfig) -> int:
    """Check every distinct combination of a sweep before any job runs; returns the number of jobs.

    ``config`` is the sweep's master configuration (as the multirun callbacks get it). Each distinct job
    configuration (trial aside) is composed as the sweeper will compose it, so an unknown ``planner=foo`` in
    a sweep list is caught here too, then :func:`_check_job` builds its cheap parts. Raises
    :class:`InputError` on the first bad input. Warnings raised meanwhile (a mesh that is not watertight) are
    printed as ``warning: ...`` lines when everything checks out.
    """
    from hydra.core.global_hydra import GlobalHydra

    if isinstance(config.trials, bool) or not isinstance(config.trials, int) or config.trials < 1:
        raise InputError(f"trials={checks.show(config.trials)}, expected a positive number of trials per combination")
    loader = GlobalHydra.instance().config_loader() if GlobalHydra.instance().is_initialized() else None
    try:
        jobs = _job_overrides(config, loader)
    except (HydraException, OmegaConfBaseException) as error:
        raise InputError(_describe(error)) from error
    distinct = {tuple(o for o in job if not o.startswith("trial=")): job for job in jobs}
    given = set(config.hydra.overrides.task)
    built: dict = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for plain, job in distinct.items():
            if loader is None or given.issuperset(plain):  # no sweep but the trials: the master config it is
                cfg = config
            else:
                try:
                    cfg = loader.load_sweep_config(config, list(job))
                except (HydraException, OmegaConfBaseException) as error:
                    raise InputError(_describe(error)) from error
            _check_job(cfg, built)
    shown = set()
    for warning in caught:
        if issubclass(warning.category, UserWarning) and str(warning.message) not in shown:
            shown.add(str(warning.message))
            print(f"warning: {_one_line(warning.message)}", file=sys.stderr, flush=True)
    return len(jobs)


# -- progress and summary ---------------------------------------------------------------------------------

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


def _progress_line(state_file: Path) -> str:
    state = json.loads(state_file.read_text())
    outcomes = (state_file.parent / "progress.log").read_text().split()
    done, failed = len(outcomes), outcomes.count("failed")
    elapsed = time.time() - state["started"]
    eta = elapsed / max(done, 1) * (state["total"] - done)  # jobs finish in parallel: wall time per job
    return (f"[ipp] {done}/{state['total']} trials done, {failed} failed, elapsed {_format_duration(elapsed)}, "
            f"ETA {_format_duration(eta)}")


def _report_progress(status: str) -> None:
    state = os.environ.get(PROGRESS_ENV)
    if not state:
        return
    with open(Path(state).parent / "progress.log", "a") as log:  # one short append per job: atomic
        log.write(status + "\n")
    print(_progress_line(Path(state)), flush=True)


def _checked(config: DictConfig) -> int:
    """:func:`preflight`, with bad input ending the command (exit 2) and a bug in the check itself reported
    as an internal error (exit 1) rather than swallowed by Hydra's callback wrapper."""
    global _PREFLIGHT_PASSED
    try:
        total = preflight(config)
    except InputError as error:
        _abort(error)
    except Exception:
        traceback.print_exc()
        print("[ipp] internal error in the pre-flight check (above); nothing ran", file=sys.stderr, flush=True)
        raise SystemExit(EXIT_FAILED) from None
    _PREFLIGHT_PASSED = True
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
        sweep_dir = Path(config.hydra.sweep.dir).absolute()
        sweep_dir.mkdir(parents=True, exist_ok=True)
        state = sweep_dir / "progress.json"
        state.write_text(json.dumps({"total": total, "started": time.time()}))
        (sweep_dir / "progress.log").write_text("")
        os.environ[PROGRESS_ENV] = str(state)  # inherited by joblib's workers and submitit's (local, sbatch) jobs
        print(f"[ipp] sweep of {total} trials on {_workers(config)}", flush=True)

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        state = Path(os.environ.pop(PROGRESS_ENV, Path(config.hydra.sweep.dir) / "progress.json"))
        outcomes = (state.parent / "progress.log").read_text().split() if state.exists() else []
        results_dir = Path(config.results_dir).absolute()
        counts = {name: outcomes.count(name) for name in ("ok", "skipped", "failed")}
        print(f"[ipp] {len(outcomes)} trials: {counts['ok']} ran, {counts['skipped']} already complete, "
              f"{counts['failed']} failed; results in {results_dir}", flush=True)
        print(f"[ipp] figures: python -m analysis.figures {results_dir} --out {results_dir / '_figures'}", flush=True)
        if counts["failed"]:
            print(f"[ipp] failed trials and their tracebacks: {results_dir / '_failed'}", file=sys.stderr)
            sys.exit(EXIT_FAILED)


@hydra.main(config_path="pkg://ipp.conf", config_name="config", version_base="1.3")
def _app(cfg: DictConfig) -> str:
    with threadpool_limits(limits=1):  # one BLAS thread per job, also when jobs run in the main process
        status = run_trial(cfg)
    _report_progress(status)
    return status


def main() -> None:
    """``python -m ipp.sweep``: the Hydra app, with bad input reported as one line and exit status 2.

    Hydra composes the configuration (an unknown ``planner=foo``, an unknown key, a malformed override)
    before any callback runs and reports its errors in several lines with status 1. Here its reporter runs
    our guard first: a Hydra or OmegaConf error raised before the pre-flight check passed is bad input. Later
    errors, and everything else, keep Hydra's own reporting.
    """
    from hydra._internal import utils as hydra_utils

    report = getattr(hydra_utils, "run_and_report", None)
    if report is None:  # a Hydra without it: its own messages and status 1
        _app()
        return

    def run_and_report(func):
        def guarded():
            try:
                return func()
            except (HydraException, OmegaConfBaseException) as error:
                if _PREFLIGHT_PASSED:
                    raise
                _abort(error)
        return report(guarded)

    with mock.patch.object(hydra_utils, "run_and_report", run_and_report):
        _app()


if __name__ == "__main__":
    main()
