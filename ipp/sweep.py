"""Hydra entry point: ``python -m ipp.sweep planner=ipp,coverage,random`` (multirun by default).

Each Hydra job is one trial: compose scene, field, prior, camera and planner from ``conf/``, fly the
mission, write one Parquet file (``ipp.records``). A trial already complete under the same configuration
is skipped, so rerunning a sweep resumes it; a trial that raises is recorded in ``_failed/`` and the sweep
goes on, exiting non-zero at the end with a summary.

Each trial records the code that ran it (:func:`code_version`, a hash of the ``ipp`` package's ``.py``
files, and the git commit when there is one), the numeric environment that computed it (``numeric_env``,
``numeric_env_id``: :func:`ipp.records.numeric_env`), the package versions (:data:`PACKAGES`) and which config
keys are not settings (``not_settings``: :data:`NOT_SETTINGS`). Input files a setting names (``scene.path``,
``field.path``) count by their contents: their SHA-256 is part of the recorded configuration
(:data:`INPUT_DIGESTS`), so editing the file reruns the trials. A trial's file name is made of plain names only
(:data:`STEM_PARTS`); anything else is bad input. The configuration hash leaves the code out on purpose (an
edit that changes no result must not rerun a whole sweep), so a resumed sweep keeps complete trials of
another code version by default and says how many in its summary; ``rerun_stale=true`` reruns them.
Planner fallbacks (``MissionResult.fallbacks``) are recorded per trial, printed with the trial, counted in
the progress line and in the summary.

Before any job runs, :func:`ipp.preflight.preflight` checks every distinct combination of the sweep. Bad
input stops the command there, with nothing written, one line on stderr (``error: budget=-5.0, expected a
positive flight time in s``) and exit status 2; HYDRA_FULL_ERROR=1 adds the traceback.

Exit status: 0 every trial complete; 1 some trial failed (recorded in ``_failed/``) or an internal error;
2 bad input (nothing ran, nothing written).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import socket
import subprocess
import sys
import time
import traceback
from importlib import metadata
from pathlib import Path
from typing import NamedTuple

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.errors import HydraException
from hydra.experimental.callback import Callback
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from threadpoolctl import threadpool_limits

from ipp import checks, records
from ipp.cache import available_cpus, kill_point, one_off_seconds
from ipp.frames import frame_cap
from ipp.map import build_prior
from ipp.preflight import InputError, abort, preflight

STREAMS = ("field", "prior", "noise", "planner")
"""Named random streams of a trial, spawned from SeedSequence([seed, trial]): every planner and prior sees
the same field and measurement noise in trial i (common random numbers)."""

HASH_EXCLUDED = ("trial", "trials", "results_dir", "cache_dir", "n_jobs", "rerun_stale", "records")  # which, where,
# how (records: what _aux/ keeps for the viewer): not what is computed.
# The protocol group (conf/protocol/) records no name or node of its own: it only sets leaves, so equal leaves are
# equal configurations whatever set them.
NOT_SETTINGS = (*HASH_EXCLUDED, "seed")
"""Top-level config keys that are not settings: the hash-excluded ones, and the seed (with the trial index it names
a trial's random draws, not a configuration). Recorded in every trial (``not_settings``): analysis reads it there."""
INPUT_DIGESTS = "input_sha256"
"""Top-level key of :func:`recorded_config`: SHA-256 of every input file a setting names (:func:`input_files`), so
editing the file changes the configuration hash (its trials rerun) and the settings analysis compares."""
STEM_PARTS = ("experiment_name", "scene", "field", "prior", "planner")
"""What a trial's file name is made of (:func:`trial_stem`), besides seed, trial and hash: each is checked to be one
plain name (:func:`ipp.checks.file_part`), so nothing is written outside results_dir."""
SWEEP_KEYS = {"field": ("fixed",), "prior": ("learn", "learn_every", "learn_variance", "learn_lengthscale",
                                             "learn_per_octave")}
"""Keys of a group's node that the sweep reads itself and its ``_target_`` does not take (``field.fixed``: one
field for every trial); :func:`component` removes them before instantiating. The one list of such keys."""
OPTIONS = "options"
"""Top-level node of settings of one option of a group (``options.greedy_time`` for planner=ipp), taken by that
option's yaml as ``${options.<key>}``, so that one override composes with every option of the group."""
_OPTION_REFERENCE = re.compile(r"\$\{" + OPTIONS + r"\.(\w+)\}")
PACKAGES = ("ipp", "numpy", "scipy", "threadpoolctl", "trimesh", "embreex", "rtree", "networkx", "manifold3d",
            "pygeodesic", "potpourri3d", "robust-laplacian", "cma", "hydra-core", "omegaconf", "pandas", "pyarrow",
            "joblib")
"""Every package whose version can change a result (the imports of ipp/: numerics, meshes and their ray casting,
proximity, normals repair and booleans, geodesics, the Laplacian, CMA-ES, config composition, records), recorded per
trial as ``versions``."""
PROGRESS_ENV = "IPP_SWEEP_PROGRESS"
EXIT_FAILED = 1  # some trial failed (see results_dir/_failed/), or an internal error
STALE_NOTE = ("{n} complete trials are from another code version (ipp source changed since they ran): kept; "
              "rerun_stale=true reruns them")


def trial_streams(seed: int, trial: int, fixed_field: bool = False) -> dict[str, np.random.Generator]:
    """The trial's named generators (:data:`STREAMS`), independent of planner and prior. ``fixed_field``
    (``field.fixed``): the field stream comes from SeedSequence([seed]) alone, the same field in every trial."""
    if not isinstance(fixed_field, bool):
        raise TypeError(f"field.fixed={fixed_field!r}, expected true or false")
    children = np.random.SeedSequence([int(seed), int(trial)]).spawn(len(STREAMS))
    streams = {name: np.random.default_rng(child) for name, child in zip(STREAMS, children, strict=True)}
    if fixed_field:
        streams["field"] = np.random.default_rng(np.random.SeedSequence([int(seed)]))
    return streams


def input_files(plain: dict) -> dict[str, str]:
    """The input files a resolved configuration names: ``{dotted key: path}`` for every string leaf called ``path``
    or ``*_path`` (``scene.path``, ``field.path``), outside :data:`HASH_EXCLUDED`."""
    found = {}

    def walk(node: dict, prefix: str) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            elif isinstance(value, str) and (key == "path" or str(key).endswith("_path")):
                found[f"{prefix}{key}"] = value

    walk({k: v for k, v in plain.items() if k not in HASH_EXCLUDED}, "")
    return found


def file_digest(path: str) -> str | None:
    """SHA-256 of the file's bytes (``path`` as the components open it: ``~`` expanded, relative to the working
    folder), or None if it cannot be read (its trial then fails on opening it, and says so)."""
    digest = hashlib.sha256()
    try:
        with open(Path(path).expanduser(), "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def recorded_config(cfg: DictConfig) -> dict:
    """The resolved configuration a trial records and hashes: every leaf, except the :data:`OPTIONS` leaves that
    none of its other settings refers to (a coverage trial's ``options.greedy_time``). So a switch of an option
    this trial does not use leaves it equal (reused on resume), and the trial records only the options it ran.
    A configuration naming input files (``scene.path``) gains :data:`INPUT_DIGESTS`, their contents' SHA-256
    (:func:`input_files`): the path says where, the digest what was read."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    if OPTIONS in plain:
        raw = OmegaConf.to_container(cfg, resolve=False)
        raw.pop(OPTIONS)
        used = set(_OPTION_REFERENCE.findall(json.dumps(raw, default=str)))
        plain[OPTIONS] = {key: value for key, value in plain[OPTIONS].items() if key in used}
    files = input_files(plain)
    if files:  # only then: the hash of every other configuration is what it was
        plain[INPUT_DIGESTS] = {key: file_digest(path) for key, path in files.items()}
    return plain


def config_hash(cfg: DictConfig) -> str:
    """SHA-256 of :func:`recorded_config` without the trial index and where things are written."""
    plain = recorded_config(cfg)
    for key in HASH_EXCLUDED:
        plain.pop(key, None)
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()


def component(cfg: DictConfig, group: str) -> DictConfig:
    """``cfg[group]`` resolved, without the keys the sweep reads itself (:data:`SWEEP_KEYS`): what its
    ``_target_`` is called with. A node declaring ``cache: null`` gets ``cache_dir`` there (where the target
    caches, not a setting: the hash sees only the null)."""
    plain = OmegaConf.to_container(cfg[group], resolve=True)
    for key in SWEEP_KEYS.get(group, ()):
        plain.pop(key, None)
    if "cache" in plain and plain["cache"] is None:
        plain["cache"] = cfg.cache_dir
    return OmegaConf.create(plain)


def mission_settings(cfg: DictConfig):
    """``(World.imaging, run_mission's trace)`` from ``mission.*`` and ``metrics.trace``, validated (ValueError
    naming the key)."""
    from ipp.imaging import Imaging
    from ipp.mission import TRACES

    if cfg.metrics.trace not in TRACES:
        raise ValueError(f"metrics.trace={cfg.metrics.trace!r}, expected one of {', '.join(TRACES)}")
    return Imaging(**OmegaConf.to_container(cfg.mission, resolve=True)), str(cfg.metrics.trace)


def _choices(cfg: DictConfig | None = None) -> dict[str, str]:
    """The config-group options of this job (``planner=...`` etc.): from ``cfg.hydra`` where the configuration
    holds it (the sweep's pre-flight composes every job with it), else Hydra's running job's; outside Hydra, {}."""
    if cfg is not None and "hydra" in cfg:
        return dict(cfg.hydra.runtime.choices)
    try:
        return dict(HydraConfig.get().runtime.choices)
    except ValueError:
        return {}


def _labels(cfg: DictConfig, scene_name: str, digest: str) -> dict:
    choices = _choices()
    target = {group: str(cfg[group]["_target_"]).rsplit(".", 1)[-1] for group in ("field", "prior", "planner")}
    target["map"] = str(cfg.map.kind)  # the map group's option is its kind (conf/map/)
    return {"experiment": cfg.experiment_name, "scene": scene_name,
            **{group: choices.get(group, target[group]) for group in ("field", "prior", "map", "planner")},
            "trial": int(cfg.trial), "seed": int(cfg.seed), "config_hash": digest}


def trial_stem(cfg: DictConfig, digest: str) -> str:
    """File name of a trial: readable labels (:data:`STEM_PARTS`: the experiment name and the group choices) plus
    the configuration hash (so changed settings rerun). A part that is not one plain name (a path separator,
    ``..``, NUL: :func:`ipp.checks.file_part`) raises a one-line ValueError naming it: nothing may land outside
    results_dir."""
    choices = _choices(cfg)
    parts = {key: cfg.experiment_name if key == "experiment_name" else choices.get(key, key) for key in STEM_PARTS}
    for key, value in parts.items():
        checks.file_part(key, value)
    return "-".join(parts.values()) + f"-seed{int(cfg.seed)}-trial{int(cfg.trial):03d}-{digest[:10]}"


def _git_sha() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def source_hash(root: Path) -> str:
    """SHA-256 over the ``.py`` files under ``root`` (relative path and bytes of each, sorted by path)."""
    digest = hashlib.sha256()
    for path in sorted(Path(root).rglob("*.py"), key=lambda p: p.relative_to(root).as_posix()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\x00" + path.read_bytes() + b"\x00")
    return digest.hexdigest()


def code_version() -> str:
    """The code that runs trials: :func:`source_hash` of the installed ``ipp`` package (about 1 ms; not
    cached, because a module-level cache would not pickle into joblib's workers when this runs as __main__).

    Unlike ``git rev-parse`` it works for a non-editable install (CI installs from a clean clone into
    site-packages, where there is no repository: ``git_sha`` is "unknown" there) and ignores edits outside the
    package's code (README, tests, the configs, which the config hash covers).
    """
    return source_hash(Path(__file__).resolve().parent)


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
    imaging, _ = mission_settings(cfg)
    return World.build(scene, instantiate(cfg.sensor), cache=cfg.cache_dir, library=library, imaging=imaging,
                       yaw_spacing=cfg.library.yaw_spacing, library_kind=cfg.library.kind, limits=limits,
                       coefficients=t.coefficients, derivative=t.derivative, time_rule=t.time_rule,
                       enforce_limits=t.enforce_limits)


def _write_aux(results_dir: Path, stem: str, scene, truth, result, frames_cap: int | None = None) -> None:
    """The trial's ``_aux/`` files (layout: :mod:`ipp.records`): the mesh once per scene, the legacy three
    snapshots (``maps``), the flown path and, from ``result.frames`` (:class:`ipp.frames.Frames`), ``frames``
    (per facet: float32 ``mean_KKK`` / ``var_KKK`` after at most ``frames_cap`` images evenly spaced in time;
    metadata ``times`` of every image, ``kept`` image indices) and ``seen`` (the ragged facets seen: one row per
    (image, facet), sorted by image)."""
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
    flown = getattr(result, "paths", None) or [result.path]  # a fleet's every UAV, else the one path
    path = pd.concat([pd.DataFrame(p, columns=["t", "x", "y", "z", "yaw"]).assign(uav=np.int32(k))
                      for k, p in enumerate(flown)], ignore_index=True)
    records.write_table(aux / f"{stem}.path.parquet", path, {})
    frames = getattr(result, "frames", None)
    if frames is not None and len(frames):
        kept = frames.spaced(frames_cap if frames_cap is not None else len(frames))
        columns = {"facet": np.arange(scene.n_facets, dtype=np.int32)}
        for k in kept:
            columns[f"mean_{k:03d}"], columns[f"var_{k:03d}"] = frames.mean[k], frames.variance[k]
        records.write_table(aux / f"{stem}.frames.parquet", pd.DataFrame(columns),
                            {"times": frames.times, "kept": kept.tolist(), "scene_key": scene.key})
        seen, offsets = frames.ragged()
        image = np.repeat(np.arange(len(frames), dtype=np.int32), np.diff(offsets))
        records.write_table(aux / f"{stem}.seen.parquet", pd.DataFrame({"image": image, "facet": seen}),
                            {"times": frames.times})


class Outcome(NamedTuple):
    """What one job did: ``status`` (see :data:`STATUSES`) and the trial's planner ``fallbacks``."""

    status: str
    fallbacks: int = 0


STATUSES = {"ok": "ran", "rerun": "ran again: complete, but from another code version (rerun_stale=true)",
            "skipped": "already complete", "stale": "already complete from another code version, kept",
            "failed": "failed"}


def run_trial(cfg: DictConfig) -> Outcome:
    """One trial of the sweep. A complete trial of the same configuration is skipped (``"skipped"``), or, when
    its code version differs, kept (``"stale"``) unless ``cfg.rerun_stale`` (then it runs: ``"rerun"``)."""
    from ipp.fleet import fly

    results_dir = Path(cfg.results_dir).expanduser().absolute()
    digest = config_hash(cfg)
    stem = trial_stem(cfg, digest)
    target = results_dir / f"{stem}.parquet"
    failure = results_dir / "_failed" / f"{stem}.json"
    version = code_version()
    existing = records.complete_metadata(target)
    if existing is not None:
        failure.unlink(missing_ok=True)  # a run killed between the two steps below left it behind
        kept = Outcome("skipped", int(existing.get("fallbacks", 0)))
        if existing.get("code_version") == version:
            return kept
        if not cfg.get("rerun_stale", False):
            return kept._replace(status="stale")
    started = time.perf_counter()
    try:
        streams = trial_streams(cfg.seed, cfg.trial, fixed_field=cfg.field.fixed)
        # flight box: the camera's range beyond the mesh
        scene = instantiate(component(cfg, "scene"), margin=cfg.sensor.max_range)
        truth = _call(component(cfg, "field"), streams["field"], scene=scene)
        map_settings = instantiate(cfg.map)  # ipp.map.MapSettings: the backend and, low-rank, its rank
        prior = build_prior(map_settings, scene, lambda: _call(component(cfg, "prior"), streams["prior"], scene=scene,
                                                               cache=cfg.cache_dir),
                            str(cfg.prior._target_), OmegaConf.to_container(component(cfg, "prior")), cfg.cache_dir)
        world = build_world(cfg, scene)
        planner = instantiate(cfg.planner)
        result = fly(cfg, world, planner, prior, truth, streams, trace=mission_settings(cfg)[1])  # ipp.fleet
        kill_point("trial", stem)
        health = result.final_map.health()  # the backend's own check (ipp.map)
        if not health["covariance_ok"]:
            print(f"[ipp] warning: trial {stem}: final covariance not symmetric PSD (symmetry error "
                  f"{health['final_symmetry_error']:.3g}, min eigenvalue {health['final_min_eigenvalue']}, "
                  f"trace {health['final_trace']:.3g}); recorded as covariance_ok=false", file=sys.stderr)
        fallbacks = _fallbacks(result)
        if fallbacks:
            print(f"[ipp] warning: trial {stem}: {fallbacks} planner fallback(s), recorded as fallbacks="
                  f"{fallbacks}; first: {(result.planner_notes or ['(no note)'])[0]}", file=sys.stderr, flush=True)
        table = records.trial_table(result.records, _labels(cfg, scene.name, digest))
        meta = {"config": recorded_config(cfg), "config_hash": digest,
                "code_version": version, "git_sha": _git_sha(), "not_settings": list(NOT_SETTINGS),
                "versions": _versions(), **records.numeric_provenance(), "prior_min_eigenvalue": prior.min_eigenvalue,
                "prior_correction": prior.correction, "map": getattr(prior, "info", {"kind": "dense"}),
                "status": "ok", "budget": float(cfg.budget),
                "unobservable_facets": getattr(planner, "unobservable", None), "planner_notes": result.planner_notes,
                "fallbacks": fallbacks, **health, **getattr(result, "meta", {}),  # ipp.fleet: starts, learned
                "wall_s": time.perf_counter() - started}
        _write_aux(results_dir, stem, scene, truth, result,
                   frame_cap(cfg.records.frames, cfg.records.frames_mb, scene.n_facets))
        records.write_table(target, table, meta)  # last: its presence means the trial is complete
        failure.unlink(missing_ok=True)
        return Outcome("ok" if existing is None else "rerun", fallbacks)
    except Exception as error:  # the sweep goes on; the trial is retried on the next run
        records.write_failure(failure, {
            "status": "failed", "error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc(),
            "config": OmegaConf.to_container(cfg, resolve=True), "wall_s": time.perf_counter() - started})
        print(f"[ipp] trial {stem} failed: {type(error).__name__}: {error}", file=sys.stderr, flush=True)
        return Outcome("failed")


def _fallbacks(result) -> int:
    """``result.fallbacks``, checked: a count of planner fallbacks (0 for a MissionResult without the field)."""
    count = getattr(result, "fallbacks", 0)
    if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
        raise TypeError(f"MissionResult.fallbacks={count!r}, expected a non-negative int")
    return int(count)


# -- pre-flight (ipp.preflight), then progress and summary ----------------------------------------------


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


def _report_progress(outcome: Outcome, seconds: float | None = None, one_off: float = 0.0) -> None:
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


@hydra.main(config_path="pkg://ipp.conf", config_name="config", version_base="1.3")
def _app(cfg: DictConfig) -> str:
    started, one_off = time.perf_counter(), one_off_seconds()
    with threadpool_limits(limits=1):  # one BLAS thread per job, also when jobs run in the main process
        outcome = run_trial(cfg)
    _report_progress(outcome, time.perf_counter() - started, one_off_seconds() - one_off)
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
    arguments = sys.argv[1:]
    flags = [argument for argument in arguments if argument.startswith("-")]
    if all(flag in ("-m", "--multirun") for flag in flags):
        _compose_or_abort([argument for argument in arguments if not argument.startswith("-")], bool(flags))
    _app()


if __name__ == "__main__":
    main()
