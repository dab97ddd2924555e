"""One trial's work: build the scene, field, prior, world and planner of a configuration, fly the mission, write
its records (:mod:`ipp.records`): one Parquet file, its ``_aux/`` files, and on failure ``_failed/<stem>.json``.

A trial already complete under the same configuration is skipped, so rerunning a sweep resumes it; a complete
trial of another code version is kept (``"stale"``) unless ``rerun_stale=true``. A trial that raises is recorded
in ``_failed/`` and the sweep goes on. Planner fallbacks (``MissionResult.fallbacks``) are recorded per trial and
printed with it.
"""

from __future__ import annotations

import datetime
import inspect
import math
import sys
import time
import traceback
from pathlib import Path
from typing import NamedTuple

import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ipp import plugins, records
from ipp.cache import cache_lookups, kill_point, one_off_seconds
from ipp.config import (
    CONFIG_SCHEMA,
    NOT_SETTINGS,
    _task_overrides,
    build_scene,
    component,
    config_hash,
    effective,
    labels,
    recorded_config,
    trial_stem,
)
from ipp.frames import frame_cap
from ipp.map import build_prior
from ipp.provenance import cache_use, code_version, machine_load, provenance

STREAMS = ("field", "prior", "noise", "planner")
"""Named random streams of a trial, spawned from SeedSequence([seed, trial]): every planner and prior sees
the same field and measurement noise in trial i (common random numbers)."""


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



def mission_settings(cfg: DictConfig):
    """``(World.imaging, run_mission's trace)`` from ``mission.*`` and ``metrics.trace``, validated (ValueError
    naming the key)."""
    from ipp.imaging import Imaging
    from ipp.mission import TRACES

    if cfg.metrics.trace not in TRACES:
        raise ValueError(f"metrics.trace={cfg.metrics.trace!r}, expected one of {', '.join(TRACES)}")
    return Imaging(**OmegaConf.to_container(cfg.mission, resolve=True)), str(cfg.metrics.trace)



def takes_rng(target: str) -> bool:
    """Whether ``target`` (a field's, prior's function) declares the builder protocol's ``rng`` parameter."""
    from hydra.utils import get_object

    return "rng" in inspect.signature(get_object(target)).parameters


def build(node: DictConfig, stream: np.random.Generator, **objects):
    """Build ``node``'s target (a field, a prior) with live objects that must not pass through OmegaConf (the
    scene, the cache folder). The builder protocol for randomness: a target that draws random numbers declares a
    keyword parameter ``rng: numpy.random.Generator`` and gets ``stream``, the trial's stream for it (field: the
    field stream, prior: the prior stream; :data:`STREAMS`); nothing else of the trial's randomness reaches it."""
    extra = {"rng": stream} if takes_rng(str(node._target_)) else {}
    return instantiate(node, _partial_=True)(**objects, **extra)


_call = build  # its name before issue 25 (tests/test_priors.py, tests/test_sweep.py)


def build_world(cfg: DictConfig, scene):
    from ipp.planners import World
    from ipp.trajectory import EndConstraints, Limits

    t = cfg.trajectory
    limits = Limits(v_max=t.v_max, a_max=t.a_max, yaw_rate_max=math.radians(t.yaw_rate_max_deg))
    library = {"spacing": cfg.library.spacing, "band": tuple(cfg.library.band), "n_yaws": cfg.library.n_yaws}
    imaging, _ = mission_settings(cfg)
    return World.build(scene, instantiate(cfg.sensor), cache=cfg.cache_dir, library=library, imaging=imaging,
                       yaw_spacing=cfg.library.yaw_spacing, library_kind=cfg.library.kind, limits=limits,
                       coefficients=t.coefficients, derivative=t.derivative, time_rule=t.time_rule,
                       enforce_limits=t.enforce_limits, end_constraints=EndConstraints(**t.end_constraints))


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



def build_truth_and_prior(cfg: DictConfig, scene, streams: dict[str, np.random.Generator]):
    """The trial's true field (F,) (from the field stream) and its prior (the prior stream; the ``map`` backend's
    :func:`ipp.map.build_prior`), as :func:`run_trial` builds them (also :mod:`ipp.gym`'s episodes)."""
    truth = build(component(cfg, "field"), streams["field"], scene=scene)
    map_settings = instantiate(cfg.map)  # ipp.map.MapSettings: the backend and, low-rank, its rank
    prior = build_prior(map_settings, scene, lambda: build(component(cfg, "prior"), streams["prior"], scene=scene,
                                                           cache=cfg.cache_dir),
                        str(cfg.prior._target_), OmegaConf.to_container(component(cfg, "prior")), cfg.cache_dir)
    return truth, prior


def record_trial(cfg: DictConfig, target: Path, digest: str, version: str, scene, truth: np.ndarray, prior, planner,
                 result, started: float, started_utc: str, lookups, one_off, choices: dict | None = None,
                 load_start: list[float] | None = None) -> int:
    """Write a flown trial's records (:mod:`ipp.records`) at ``target`` (its ``_aux/`` files first, the trial file
    last) with the metadata every trial carries; returns its fallbacks. ``choices`` (group → option) replaces the
    labels :func:`ipp.config.labels` reads from Hydra's running job (:mod:`ipp.gym`'s episodes run outside one);
    ``load_start``: :func:`ipp.provenance.machine_load` when the trial began (recorded beside the one at its end)."""
    results_dir, stem = target.parent, target.name[:-len(".parquet")]
    health = result.final_map.health()  # the backend's own check (ipp.map)
    if not health["covariance_ok"]:
        print(f"[ipp] warning: trial {stem}: final covariance not symmetric PSD (symmetry error "
              f"{health['final_symmetry_error']:.3g}, min eigenvalue {health['final_min_eigenvalue']}, "
              f"trace {health['final_trace']:.3g}); recorded as covariance_ok=false", file=sys.stderr)
    fallbacks = _fallbacks(result)
    if fallbacks:
        print(f"[ipp] warning: trial {stem}: {fallbacks} planner fallback(s), recorded as fallbacks="
              f"{fallbacks}; first: {(result.planner_notes or ['(no note)'])[0]}", file=sys.stderr, flush=True)
    table = records.trial_table(result.records, {**labels(cfg, scene.name, digest), **(choices or {})})
    meta = {"config": recorded_config(cfg), "config_hash": digest, "config_schema": CONFIG_SCHEMA,
            **provenance(version), "job_overrides": _task_overrides(cfg), "cache": cache_use(lookups, one_off),
            "not_settings": list(NOT_SETTINGS), "prior_min_eigenvalue": prior.min_eigenvalue,
            "prior_correction": prior.correction, "map": getattr(prior, "info", {"kind": "dense"}),
            "status": "ok", "budget": float(cfg.budget),
            "unobservable_facets": getattr(planner, "unobservable", None), "planner_notes": result.planner_notes,
            "fallbacks": fallbacks, **health, **getattr(result, "meta", {}),  # ipp.fleet: starts, learned
            "started_utc": started_utc, "wall_s": time.perf_counter() - started,
            "load": {"start": load_start, "end": machine_load()}}
    _write_aux(results_dir, stem, scene, truth, result,
               frame_cap(cfg.records.frames, cfg.records.frames_mb, scene.n_facets))
    records.write_table(target, table, meta)  # last: its presence means the trial is complete
    return fallbacks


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

    plugins.activate_from_env()  # a worker process imports the user's plug-in modules too
    cfg = effective(cfg)  # its own planner's and prior's registry entries applied; what it records and runs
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
    started, lookups, one_off, load_start = time.perf_counter(), cache_lookups(), one_off_seconds(), machine_load()
    started_utc = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")  # a sweep: first start to last end
    try:
        streams = trial_streams(cfg.seed, cfg.trial, fixed_field=cfg.field.fixed)
        scene = build_scene(cfg)  # flight box: the camera's range beyond the mesh; the facet rules
        truth, prior = build_truth_and_prior(cfg, scene, streams)
        world = build_world(cfg, scene)
        planner = instantiate(cfg.planner)
        result = fly(cfg, world, planner, prior, truth, streams, trace=mission_settings(cfg)[1])  # ipp.fleet
        kill_point("trial", stem)
        fallbacks = record_trial(cfg, target, digest, version, scene, truth, prior, planner, result, started,
                                 started_utc, lookups, one_off, load_start=load_start)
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


