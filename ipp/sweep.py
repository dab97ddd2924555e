"""Hydra entry point: ``python -m ipp.sweep planner=ipp,coverage,random`` (multirun by default).

Each Hydra job is one trial: compose scene, field, prior, camera and planner from ``conf/``, fly the
mission, write one Parquet file (``ipp.records``). A trial already complete under the same configuration
is skipped, so rerunning a sweep resumes it; a trial that raises is recorded in ``_failed/`` and the sweep
goes on, exiting non-zero at the end with a summary.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import subprocess
import sys
import time
import traceback
from importlib import metadata
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from threadpoolctl import threadpool_limits

from ipp import records

STREAMS = ("field", "prior", "noise", "planner")
"""Named random streams of a trial, spawned from SeedSequence([seed, trial]): every planner and prior sees
the same field and measurement noise in trial i (common random numbers)."""

HASH_EXCLUDED = ("trial", "trials", "results_dir", "cache_dir", "n_jobs")  # which and where, not what
PACKAGES = ("ipp", "numpy", "scipy", "trimesh", "embreex", "pygeodesic", "cma", "hydra-core", "pandas",
            "pyarrow", "joblib")
PROGRESS_ENV = "IPP_SWEEP_PROGRESS"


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
    """Symmetry error and smallest eigenvalue of the final covariance (must stay >= -1e-9 × trace)."""
    return {"final_symmetry_error": float(np.abs(cov - cov.T).max()),
            "final_min_eigenvalue": float(np.linalg.eigvalsh(cov)[0]), "final_trace": float(np.trace(cov))}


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
    if records.is_complete(target):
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
        table = records.trial_table(result.records, _labels(cfg, scene.name, digest))
        meta = {"config": OmegaConf.to_container(cfg, resolve=True), "config_hash": digest, "git_sha": _git_sha(),
                "versions": _versions(), "prior_min_eigenvalue": prior.min_eigenvalue,
                "prior_correction": prior.correction, "status": "ok", "budget": float(cfg.budget),
                "unobservable_facets": getattr(planner, "unobservable", None), "planner_notes": result.planner_notes,
                **_covariance_health(result.final_map.cov), "wall_s": time.perf_counter() - started}
        _write_aux(results_dir, stem, scene, truth, result)
        records.write_table(target, table, meta)  # last: its presence means the trial is complete
        (results_dir / "_failed" / f"{stem}.json").unlink(missing_ok=True)
        return "ok"
    except Exception as error:  # the sweep goes on; the trial is retried on the next run
        records.write_failure(results_dir / "_failed" / f"{stem}.json", {
            "status": "failed", "error": f"{type(error).__name__}: {error}", "traceback": traceback.format_exc(),
            "config": OmegaConf.to_container(cfg, resolve=True), "wall_s": time.perf_counter() - started})
        print(f"[ipp] trial {stem} failed: {type(error).__name__}: {error}", file=sys.stderr, flush=True)
        return "failed"


# -- progress and summary ---------------------------------------------------------------------------------

def _count_jobs(config: DictConfig) -> int:
    """How many jobs Hydra's basic sweeper will launch for this command (sweeper params + overrides)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    params = [f"{key}={value}" for key, value in (config.hydra.sweeper.params or {}).items()]
    overrides = OverridesParser.create().parse_overrides(params + list(config.hydra.overrides.task))
    return sum(len(batch) for batch in BasicSweeper.split_arguments(overrides, None))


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


class SweepProgress(Callback):
    """Counts the sweep's jobs at the start, prints where results went and how to draw the figures at the
    end, and makes the command exit non-zero when a trial failed."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        sweep_dir = Path(config.hydra.sweep.dir).absolute()
        sweep_dir.mkdir(parents=True, exist_ok=True)
        state = sweep_dir / "progress.json"
        total = _count_jobs(config)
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
            sys.exit(1)


@hydra.main(config_path="pkg://ipp.conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> str:
    with threadpool_limits(limits=1):  # one BLAS thread per job, also when jobs run in the main process
        status = run_trial(cfg)
    _report_progress(status)
    return status


if __name__ == "__main__":
    main()
