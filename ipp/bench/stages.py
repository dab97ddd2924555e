"""The stages of the scale curve (:mod:`ipp.bench.scale`), each run alone in a child process
(``python -m ipp.bench --stage NAME``, :func:`stage_main`): geodesics, prior, ESDF, library, yaw table, objective,
replan, trial, its profile, and the low-rank vs dense comparison. A stage takes the size's scene and the options
and returns its metrics (``time_s`` and more); the child adds its peak RSS."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np

from ipp.bench import interleaved_times, max_relative_difference, median_time, once, one_blas_thread, write_json
from ipp.bench.stand_in import require_distances, write_stand_in
from ipp.bench.workload import routes, visibility

SCALE_STAGES = ("geodesics", "prior", "esdf", "library", "yaw_table", "objective", "replan", "trial", "profile",
                "compare")
NOT_FAILED = ("ok", "n/a", "shared")
"""Statuses that are not failures: ``n/a`` a stage the row does not need (geodesics of ``lbmatern``, the
dense comparison of a dense row or above the dense limit), ``shared`` measured in the size's first row."""
SCENES = ("tank", "airliner")
GEODESIC_SAMPLE = 24  # sources timed at every size; MMP from one source is one independent propagation
GEODESIC_SAMPLE_LARGE, LARGE_FACETS = 4, 20_000  # above LARGE_FACETS, MMP takes seconds per source
OBJECTIVE_TRAJECTORIES, REFERENCE_TRAJECTORIES = 20, 3
PROFILE_GROUPS = {  # share of the trial's time: (function name, files it is defined in)
    "pwp": ("_gram", ("ipp/map/dense.py",)),  # P W P formation, on the first replan (GaussianMap.cov_squared)
    "fusion": ("fuse", ("ipp/map/dense.py", "ipp/map/lowrank.py")),
    "gain": ("__call__", ("ipp/map/dense.py", "ipp/map/lowrank.py")),  # the backends' gain callables
    "visibility": ("views", ("ipp/sensors.py",)),  # Camera.views
    "trajectories": ("through", ("ipp/trajectory.py",)),
    "collision": ("__call__", ("ipp/geometry.py",)),  # ESDF.__call__
}


def _peak_mb() -> float:
    """Peak resident set size of this process so far, MB: Linux's ``VmHWM``, the high-water mark of this
    program's own memory. ``ru_maxrss`` (KB) is only the fallback: Linux carries it across ``execve``, so a
    child started by subprocess (vfork + exec) would report its parent's peak if that was larger."""
    import resource

    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def stage_geodesics(scene, options) -> dict:
    """Exact MMP from a fixed sample of 24 facets (4 above 20k facets; per-source time, extrapolated × F) and
    the heat method from the same sample; the full ``facet_distances`` the mGP prior will read (its
    ``geodesic.method=auto`` key): exact up to ``exact_limit`` facets, else the heat method where auto takes
    it, else a graph stand-in stored under the exact key. All on one core (a cold cache in a sweep spreads
    the sources over every core instead). ``n/a`` for a prior that needs no geodesics."""
    from ipp.geodesic import MATRIX_MAX_FACETS, distances_from, facet_distances, resolve_method

    n_sample = GEODESIC_SAMPLE if scene.n_facets <= LARGE_FACETS else GEODESIC_SAMPLE_LARGE
    sources = np.random.default_rng(0).choice(scene.n_facets, n_sample, replace=False)
    sample_s, _ = once(lambda: distances_from(scene, sources, method="exact"))
    heat_s, _ = once(lambda: distances_from(scene, sources, method="heat"))  # includes one factorisation
    per_source = sample_s / n_sample
    out = {"per_source_s": per_source, "extrapolated_s": per_source * scene.n_facets, "sample": n_sample,
           "heat_per_source_s": heat_s / n_sample, "method": resolve_method("auto", scene.n_facets)}
    if scene.n_facets <= options.exact_limit or (out["method"] == "heat" and scene.n_facets <= MATRIX_MAX_FACETS):
        # one process, like the sample and every other stage: the extrapolation is checked like for like
        out["measured_s"] = once(lambda: facet_distances(scene, cache=options.cache, n_jobs=1))[0]
        exact = out["method"] == "exact"
        out.update(time_s=out["measured_s"] if exact else out["extrapolated_s"], stand_in=False,
                   extrapolated=not exact, heat_s=None if exact else out["measured_s"])
        if not exact:
            out["measured_s"] = None  # the exact matrix was not computed: only its extrapolation
    else:
        out["stand_in_s"] = once(lambda: write_stand_in(scene, options.cache))[0]
        out.update(time_s=out["extrapolated_s"], stand_in=True, extrapolated=True)
    out["cached_s"] = once(lambda: facet_distances(scene, cache=options.cache))[0]  # reading it back
    return out


def _prior_config(name: str) -> dict:
    """The settings of ``conf/prior/<name>.yaml`` (``_target_`` included), as the sweep passes them."""
    from omegaconf import OmegaConf

    return OmegaConf.to_container(OmegaConf.load(Path(__file__).parents[1] / "conf" / "prior" / f"{name}.yaml"))


def build_bench_prior(scene, cache, map_kind: str, prior: str, planning: str = "full"):
    """The prior of a row, as the sweep builds it (:func:`ipp.map.build_prior` with the default map settings
    of ``map_kind``, ``map.planning=planning`` for low-rank, and the configured ``prior``): dense mGP reads the
    cached geodesics, low-rank priors build their basis (and landmarks, and the planning proxy) themselves."""
    from hydra.utils import instantiate

    from ipp.map import MapSettings, build_prior

    node = _prior_config(prior)
    params = {key: value for key, value in node.items() if key != "_target_"}

    def dense():
        return instantiate(node, _partial_=True)(scene=scene, cache=cache)

    settings = MapSettings(kind=map_kind, planning=planning if map_kind == "lowrank" else "full")
    return build_prior(settings, scene, dense, node["_target_"], params, cache)


def stage_prior(scene, options) -> dict:
    """The row's prior cold: dense mGP after the geodesics (reading d_g from the cache, the Matérn kernel,
    the nearest-PSD eigendecomposition, storing the repaired matrix); low-rank, its basis and prior."""
    if options.prior == "mgp" and options.map == "dense":
        require_distances(scene, options.cache)
    seconds, prior = once(lambda: build_bench_prior(scene, options.cache, options.map, options.prior,
                                                    options.planning))
    out = {"time_s": seconds}
    for key in ("min_eigenvalue", "correction", "rank", "truncation_error"):
        value = getattr(prior, key, None)
        if isinstance(value, (int, float, np.integer, np.floating)):
            out[key] = float(value)
    basis = getattr(prior, "basis", None)
    if basis is not None:
        out["rank"] = int(np.shape(basis)[1])
    return out


def stage_esdf(scene, options) -> dict:
    """``ESDF.build`` cold."""
    from ipp.geometry import ESDF

    seconds, esdf = once(lambda: ESDF.build(scene, directory=options.cache))
    return {"time_s": seconds, "nodes": int(esdf.values.size)}


def stage_library(scene, options) -> dict:
    """``build_library`` cold (with the ESDF from the cache), as ``World.build`` calls it."""
    from ipp.geometry import ESDF
    from ipp.sensors import Camera
    from ipp.viewpoints import build_library

    esdf = ESDF.build(scene, directory=options.cache)
    seconds, library = once(lambda: build_library(scene, Camera(), esdf, directory=options.cache))
    return {"time_s": seconds, "poses": len(library)}


def stage_yaw_table(scene, options) -> dict:
    """``build_yaw_table`` cold (with the ESDF from the cache), as ``World.build`` calls it."""
    from ipp.geometry import ESDF
    from ipp.sensors import Camera
    from ipp.viewpoints import YAW_SPACING, build_yaw_table

    esdf = ESDF.build(scene, directory=options.cache)
    seconds, _ = once(lambda: build_yaw_table(scene, Camera(), esdf, YAW_SPACING, directory=options.cache))
    return {"time_s": seconds}


def _world_and_prior(scene, options):
    """The world and the row's prior of ``scene`` from the size's cache (built by the earlier stages)."""
    from ipp.planners import World

    if options.prior == "mgp" and options.map == "dense":
        require_distances(scene, options.cache)
    return (World.build(scene, cache=options.cache),
            build_bench_prior(scene, options.cache, options.map, options.prior, options.planning))


def _world_and_map(scene, options):
    """The world and a fresh map of the row's prior (the prior itself dropped: one F×F fewer in the peak)."""
    from ipp.map import from_prior

    world, prior = _world_and_prior(scene, options)
    return world, from_prior(prior, scene.mapped)


def sequential_gain(gmap, views, noise) -> float:
    """The reference of the fast gain on any backend: a copy of the map, one ``fuse_covariance`` per image
    (its own Kalman update, Eq. 4), the drop of Tr(P) over mapped facets."""
    posterior = gmap.copy()
    for image in range(len(views.indptr) - 1):
        span = slice(views.indptr[image], views.indptr[image + 1])
        posterior.fuse_covariance(views.facets[span], noise[span])
    return gmap.trace() - posterior.trace()


def stage_objective(scene, options) -> dict:
    """``Objective`` setup (forms P W P), the fast gain per evaluation on 20 random trajectories, and the
    sequential reference (this package's update per image, :func:`fused_gain`) on 3 of them, visibility
    computed once for both: speedup on those 3, max rel. diff."""
    from ipp.planners import Objective

    world, gmap = _world_and_map(scene, options)
    paths = [world.trajectory(route) for route in routes(world, np.random.default_rng(0), OBJECTIVE_TRAJECTORIES)]
    setup_s, objective = once(lambda: Objective(world, gmap, 0.0, options.trial_budget, 100.0))
    views, noise = visibility(world, objective, paths)

    def fast(count):
        return [objective.gain(v.facets, r) for v, r in zip(views[:count], noise[:count], strict=True)]

    gains, fast_s = fast(len(views)), median_time(lambda: fast(len(views)), options.repeats)
    checked = REFERENCE_TRAJECTORIES
    pairs = list(zip(views, noise, strict=True))[:checked]

    def sequential():
        return [sequential_gain(gmap, v, r) for v, r in pairs]

    reference = sequential()
    times = interleaved_times({"fast": partial(fast, checked), "reference": sequential}, options.repeats)
    max_rel = max_relative_difference(gains[:checked], reference)
    return {"time_s": setup_s, "setup_s": setup_s, "fast_s": fast_s / len(views),
            "reference_s": float(np.median(times["reference"])) / checked,
            "speedup": float(np.median(times["reference"] / times["fast"])), "max_rel_diff": max_rel,
            "images_per_trajectory": float(np.mean([len(v.indptr) - 1 for v in views]))}


def stage_replan(scene, options) -> dict:
    """One ``InformativePlanner().plan`` (greedy + CMA-ES 45 iterations) from the scene's start, with P W P
    formed beforehand (``pwp_s``), as at every replan of a mission after the first."""
    from ipp.planners import InformativePlanner

    world, gmap = _world_and_map(scene, options)
    pwp_s = once(lambda: gmap.cov_squared)[0] if hasattr(gmap, "cov_squared") else None  # dense: P W P
    planner = InformativePlanner()
    seconds, _ = once(lambda: planner.plan(world, gmap, scene.start, 0.0, options.trial_budget,
                                           np.random.default_rng(1)))
    report = planner.report
    return {"time_s": seconds, "pwp_s": pwp_s, "greedy_s": report.greedy_s, "cmaes_s": report.cmaes_s,
            "evaluations": report.evaluations, "chosen": report.chosen}


def _mission(scene, options, planner=None, prior=None):
    """A function flying one mission (default the ipp planner) of ``trial_budget`` s on the heat field of
    seed 0, with the row's prior (or ``prior``)."""
    from ipp.fields import heat
    from ipp.mission import run_mission
    from ipp.planners import InformativePlanner

    world, built = _world_and_prior(scene, options) if prior is None else (_world(scene, options), prior)
    truth = heat(scene, 0)
    planner = InformativePlanner() if planner is None else planner
    return lambda: run_mission(world, planner, built, truth, options.trial_budget,
                               np.random.default_rng(1), np.random.default_rng(2))


def _world(scene, options):
    from ipp.planners import World

    return World.build(scene, cache=options.cache)


def stage_trial(scene, options) -> dict:
    """One ``run_mission`` with the ipp planner: wall time, images taken, replans, final Tr(P) and RMSE."""
    seconds, result = once(_mission(scene, options))
    last = result.records[-1]
    return {"time_s": seconds, "images": len(result.records), "replans": int(last["replan"]),
            "trace": float(last["trace"]), "rmse": float(last["rmse"])}


def stage_compare(scene, options) -> dict:
    """Low-rank against dense with the same prior on the same flight: the coverage planner (whose path does
    not depend on the map) flies ``trial_budget`` s with the row's low-rank prior and with the dense prior
    of the same name; the largest relative Tr(P) difference and the largest RMSE difference over the
    images. ``n/a`` in dense rows and above the dense limit."""
    from ipp.planners import CoveragePlanner

    if options.prior == "mgp":
        require_distances(scene, options.cache)
    flights = {}
    for kind in ("lowrank", "dense"):
        prior = build_bench_prior(scene, options.cache, kind, options.prior)
        seconds, result = once(_mission(scene, options, CoveragePlanner(), prior))
        flights[kind] = (seconds, np.array([(r["trace"], r["rmse"]) for r in result.records]))
        del prior
    (low_s, low), (dense_s, dense) = flights["lowrank"], flights["dense"]
    trace_rel = np.abs(low[:, 0] - dense[:, 0]) / np.abs(dense[:, 0])
    return {"time_s": low_s, "dense_s": dense_s, "images": len(low), "max_trace_rel_diff": float(trace_rel.max()),
            "final_trace_rel_diff": float(trace_rel[-1]), "max_rmse_diff": float(np.abs(low[:, 1] - dense[:, 1]).max()),
            "final_rmse_diff": float(low[-1, 1] - dense[-1, 1]), "final_trace": float(low[-1, 0]),
            "final_rmse": float(low[-1, 1])}


def stage_profile(scene, options) -> dict:
    """The same mission under cProfile: shares of its time in P W P formation, fusion, gain, visibility,
    trajectories, collision checks, CMA-ES internals and the rest (from pstats' cumulative times)."""
    import cProfile
    import pstats

    fly = _mission(scene, options)
    profiler = cProfile.Profile()
    seconds, _ = once(lambda: profiler.runcall(fly))
    return {"time_s": seconds, "shares": profile_shares(pstats.Stats(profiler).stats)}


def _in_file(filename: str, suffix: str) -> bool:
    return filename.replace("\\", "/").endswith(suffix)


def _in_package(filename: str, package: str) -> bool:
    return package in Path(filename).parts


def profile_shares(stats: dict) -> dict:
    """Shares (0–1) of ``run_mission``'s cumulative time per :data:`PROFILE_GROUPS` group, ``cmaes`` (time in
    calls from ipp into module ``cma``: its internals, not our objective, which the ask/tell loop keeps
    outside) and ``other``; ``stats`` is ``pstats.Stats(...).stats``."""
    total = sum(entry[3] for (file, _, name), entry in stats.items()
                if name == "run_mission" and _in_file(file, "ipp/mission.py"))
    total = total or max(entry[3] for entry in stats.values())
    seconds = {group: sum(entry[3] for (file, _, name), entry in stats.items()
                          if name == function and any(_in_file(file, suffix) for suffix in suffixes))
               for group, (function, suffixes) in PROFILE_GROUPS.items()}
    seconds["cmaes"] = sum(edge[3] for (file, _, _), entry in stats.items() if _in_package(file, "cma")
                           for caller, edge in entry[4].items() if _in_package(caller[0], "ipp"))
    shares = {group: value / total for group, value in seconds.items()}
    shares["other"] = max(0.0, 1.0 - sum(shares.values()))
    return shares


STAGE_FUNCTIONS = {"geodesics": stage_geodesics, "prior": stage_prior, "esdf": stage_esdf,
                   "library": stage_library, "yaw_table": stage_yaw_table, "objective": stage_objective,
                   "replan": stage_replan, "trial": stage_trial, "profile": stage_profile, "compare": stage_compare}


def make_scene(name: str, facets: int):
    """The bench's scene ``name`` (:data:`SCENES`) with about ``facets`` facets."""
    from ipp.scenes import airliner, cylinder_tank

    if name not in SCENES:
        raise ValueError(f"--scenes {name!r}, expected one of {', '.join(SCENES)}")
    return cylinder_tank(facets=facets) if name == "tank" else airliner(facets=facets)


def scene_file(cache: str) -> Path:
    return Path(cache) / "_scene.pkl"


def _load_scene(args):
    """The size's scene, pickled by the parent into its cache (the airliner takes ~45 s to build at 100k
    facets: once per size, not once per stage); built afresh if there is none (a stage run by hand)."""
    import pickle

    path = scene_file(args.cache) if args.cache else None
    if path is not None and path.exists():
        with open(path, "rb") as handle:
            return pickle.load(handle)
    return make_scene(args.scene, args.facets)


def stage_main(args) -> int:
    """Child process: run one stage on the size's scene, write its metrics and this process's peak RSS
    (imports + scene + stage) to ``args.result`` as JSON; 1 if the stage raised."""
    baseline = _peak_mb()
    with one_blas_thread():
        try:
            out = {"status": "ok", **STAGE_FUNCTIONS[args.stage](_load_scene(args), args)}
        except Exception as error:  # MemoryError included: report it, and the parent goes on
            out = {"status": "failed", "error": f"{type(error).__name__}: {error}"}
    out.update(peak_mb=_peak_mb(), baseline_mb=baseline)
    write_json(args.result, out)
    return 0 if out["status"] in NOT_FAILED else 1
