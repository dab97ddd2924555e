"""Scale curve of ``python -m ipp.bench --full``: every stage of a trial on scenes (tank, airliner) of growing
size and on each map backend that fits (``dense`` up to ``--dense-limit`` facets, ``lowrank`` at every size),
each stage in its own process (wall time and peak RSS), the growth of each cost with F (log-log slopes per
scene and backend), a memory projection of the dense backend, and the low-rank map's Tr(P) and RMSE against
the dense one's on the same coverage flight where both fit (stage ``compare``).

A row is (scene, size, map, prior): ``dense`` rows use the paper's mGP prior (geodesics: exact MMP up to
``--exact-limit``, above it the heat method where ``geodesic.method=auto`` takes it, a graph stand-in
where auto would still take exact); ``lowrank`` rows use ``--lowrank-prior`` (default ``lbmatern``, exact in
the Laplace–Beltrami basis). The scene is built once per size (its build time is the row's ``scene_s``) and
handed to the stage children pickled; rows of one size share its ESDF, library and yaw table (measured in
the first row, marked ``shared`` in the others)."""

from __future__ import annotations

import json
import sys
import tempfile
from functools import partial
from pathlib import Path

import numpy as np

from ipp.bench import interleaved_times, max_relative_difference, median_time, once, one_blas_thread, write_json
from ipp.bench.workload import routes, visibility

SCALE_STAGES = ("geodesics", "prior", "esdf", "library", "yaw_table", "objective", "replan", "trial", "profile",
                "compare")
_WORLD = ("prior", "library", "yaw_table")
NEEDS = {"prior": ("geodesics",), "library": ("esdf",), "yaw_table": ("esdf",), "objective": _WORLD,
         "replan": _WORLD, "trial": _WORLD, "profile": _WORLD, "compare": ("library", "yaw_table")}
"""Stages a stage reads from the size's cache: if one did not finish, the stage is skipped."""
SHARED_STAGES = ("esdf", "library", "yaw_table")
"""Stages that do not depend on the map backend: measured in the first row of a size, shared by the others."""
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


def stand_in_distances(scene) -> np.ndarray:
    """(F, F) graph stand-in for d_g where exact MMP would take hours: shortest paths over
    :func:`surface_graph`, whose every link is a segment inside a face, so each path lies on the surface:
    >= d_g and >= the straight line (~3 % above d_g on average on the tank). Symmetric, zero diagonal,
    ``inf`` between connected components."""

    return _stand_in(scene)[0]


def _stand_in(scene) -> tuple[np.ndarray, float]:
    """:func:`stand_in_distances` and the largest ``|D - Dᵀ|`` its symmetrisation removed."""
    from scipy.sparse.csgraph import dijkstra

    graph, n = surface_graph(scene), scene.n_facets
    distances = np.empty((n, n))
    block = max(1, 2**25 // graph.shape[0])  # sources per call: ~256 MB of rows over all graph nodes
    for start in range(0, n, block):
        sources = np.arange(start, min(start + block, n))
        distances[sources] = dijkstra(graph, directed=False, indices=sources)[:, :n]
    asymmetry = _symmetrize_min(distances)  # paths from i and from j sum the same links in other orders
    np.fill_diagonal(distances, 0.0)
    return distances, asymmetry


def surface_graph(scene):
    """Sparse (N, N) graph over facet centroids (nodes 0..F-1), mesh vertices and edge midpoints: each
    centroid linked to its face's 3 corners and 3 edge midpoints, each midpoint to its edge's 2 ends, at
    Euclidean lengths. It holds the facet-adjacency path centroid → shared edge's midpoint → centroid;
    the corners add the directions that path lacks (alone it runs ~25 % above d_g, zig-zagging)."""
    from scipy.sparse import coo_matrix

    faces, vertices = scene.faces, scene.vertices
    n_facets, n_vertices = len(faces), len(vertices)
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)  # row 3f + k: edge k of face f
    unique, owner = np.unique(edges, axis=0, return_inverse=True)
    facet, midpoint = np.repeat(np.arange(n_facets), 3), n_facets + n_vertices + owner.ravel()
    heads = np.concatenate([facet, facet, n_facets + unique.ravel()])
    tails = np.concatenate([n_facets + faces.ravel(), midpoint,
                            n_facets + n_vertices + np.repeat(np.arange(len(unique)), 2)])
    points = np.vstack([scene.centers, vertices, vertices[unique].mean(axis=1)])
    weights = np.linalg.norm(points[heads] - points[tails], axis=1)
    return coo_matrix((weights, (heads, tails)), shape=(len(points), len(points))).tocsr()


def _symmetrize_min(matrix: np.ndarray, block: int = 512) -> float:
    """Make the square ``matrix`` symmetric in place (the smaller of each pair, i.e. the shorter path), block
    by block so no second F×F array is needed; returns the largest finite ``|M - Mᵀ|`` it removed."""
    gap = 0.0
    for start in range(0, len(matrix), block):
        rows, columns = matrix[start:start + block, start:], matrix[start:, start:start + block].T
        with np.errstate(invalid="ignore"):  # inf - inf between components
            difference = np.abs(rows - columns)
        gap = max(gap, float(np.max(difference, where=np.isfinite(difference), initial=0.0)))
        smaller = np.minimum(rows, columns)
        matrix[start:start + block, start:] = smaller
        matrix[start:, start:start + block] = smaller.T
    return gap


def _geodesic_key(scene) -> str:
    from ipp.geodesic import geodesic_key

    return geodesic_key(scene)  # the key ipp.geodesic.facet_distances stores its entry under


def write_stand_in(scene, cache) -> np.ndarray:
    """Store :func:`stand_in_distances` under the exact geodesics' cache key in ``cache``, so that the later
    stages (mgp, ...) read it as if MMP had run. Refuses the user's own cache: it would poison it."""
    from ipp.cache import cache_dir, cached

    if cache is None or cache_dir(cache).resolve() == cache_dir().resolve():
        raise ValueError("write_stand_in: give a temporary cache folder, never the user's cache")

    def compute() -> dict[str, np.ndarray]:  # the keys of ipp.geodesic's own entries
        distances, asymmetry = _stand_in(scene)
        return {"distances": distances, "max_asymmetry": np.float64(asymmetry)}

    return cached("geodesic", _geodesic_key(scene), compute, directory=cache, keys=("distances",))["distances"]


def _require_distances(scene, cache) -> None:
    """Fail fast if the geodesics stage left no entry: mgp would otherwise start exact MMP (hours at 16k)."""
    from ipp.cache import cache_dir

    if not (cache_dir(cache) / "geodesic" / f"{_geodesic_key(scene)}.npz").exists():
        raise RuntimeError(f"no geodesic distances in {cache}: the geodesics stage did not store them")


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
        _require_distances(scene, options.cache)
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
        _require_distances(scene, options.cache)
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
        _require_distances(scene, options.cache)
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


def _scene_file(cache: str) -> Path:
    return Path(cache) / "_scene.pkl"


def _load_scene(args):
    """The size's scene, pickled by the parent into its cache (the airliner takes ~45 s to build at 100k
    facets: once per size, not once per stage); built afresh if there is none (a stage run by hand)."""
    import pickle

    path = _scene_file(args.cache) if args.cache else None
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


def _child_env() -> dict:
    """The environment of a stage child: one BLAS/OpenMP thread, and this checkout's ``ipp`` first."""
    import os

    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    root = str(Path(__file__).resolve().parents[2])  # the checkout holding ipp/
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return env


def run_stage(stage: str, size: int, cache: str, options, scene: str = "tank", map_kind: str = "dense",
              prior: str = "mgp") -> dict:
    """Run ``stage`` for the ``size``-facet ``scene`` row (``map_kind``, ``prior``) in a fresh interpreter (so
    its peak RSS is its own); a child that raises, is killed (e.g. by the OOM killer) or exits without a
    result is reported, not raised."""
    import subprocess

    result = Path(cache) / f"_{stage}-{map_kind}-{prior}.json"
    command = [sys.executable, "-m", "ipp.bench", "--stage", stage, "--facets", str(size), "--cache", cache,
               "--result", str(result), "--trial-budget", str(options.trial_budget),
               "--exact-limit", str(options.exact_limit), "--repeats", str(options.repeats), "--scene", scene,
               "--map", map_kind, "--prior", prior, "--dense-limit", str(options.dense_limit),
               "--planning", options.planning]
    done = subprocess.run(command, capture_output=True, text=True, env=_child_env(), check=False)
    if result.exists():
        return json.loads(result.read_text())
    tail = "".join(f": {line}" for line in done.stderr.strip().splitlines()[-3:])
    if done.returncode < 0:
        likely = " (SIGKILL: out of memory?)" if done.returncode == -9 else ""
        return {"status": "killed", "error": f"signal {-done.returncode}{likely}{tail}"}
    return {"status": "failed", "error": f"exit status {done.returncode} without a result{tail}"}


def not_applicable(stage: str, facets: int, map_kind: str, prior: str, options) -> str | None:
    """Why ``stage`` does not apply to a row (its ``n/a`` note), or None: only dense mGP reads F×F geodesics;
    only a low-rank row within the dense limit has a dense map to compare with."""
    from ipp.map.dense import MAX_FACETS

    if stage == "geodesics" and (map_kind, prior) != ("dense", "mgp"):
        return f"map={map_kind} prior={prior} reads no F×F geodesics"
    if stage == "compare" and (map_kind == "dense" or facets > min(options.dense_limit, MAX_FACETS)):
        return "needs a low-rank row within the dense limit"
    return None


def lowrank_available() -> bool:
    """Whether the low-rank backend (``ipp.map.lowrank``) is installed in this checkout."""
    import importlib.util

    return importlib.util.find_spec("ipp.map.lowrank") is not None


def row_kinds(facets: int, options) -> list[tuple[str, str]]:
    """The (map, prior) rows of a size: dense mGP within the dense limit, low-rank ``--lowrank-prior`` at
    every size (when ``--maps`` asks for it and the backend exists)."""
    from ipp.map.dense import MAX_FACETS

    kinds = []
    if "dense" in options.maps and facets <= min(options.dense_limit, MAX_FACETS):
        kinds.append(("dense", "mgp"))
    if "lowrank" in options.maps and lowrank_available():
        kinds += [("lowrank", prior) for prior in options.lowrank_priors]
    return kinds


def scale_rows(scene_name: str, size: int, options) -> list[dict]:
    """Every stage of every (map, prior) row of the ``size``-facet ``scene_name``, one child each, sharing a
    temporary cache (removed after; the user's cache is never read or written). Prints a line per stage
    as it finishes."""
    import pickle

    scene_s, scene = once(lambda: make_scene(scene_name, size))
    rows, shared = [], {}
    with tempfile.TemporaryDirectory(prefix=f"ipp-bench-{scene_name}-{size}-") as cache:
        with open(_scene_file(cache), "wb") as handle:
            pickle.dump(scene, handle)
        for map_kind, prior in row_kinds(scene.n_facets, options):
            row = {"scene": scene_name, "size": size, "facets": scene.n_facets, "mapped": int(scene.mapped.sum()),
                   "map": map_kind, "prior": prior, "scene_s": scene_s, "stages": {},
                   "planning": options.planning if map_kind == "lowrank" else "full"}
            for stage in SCALE_STAGES:
                missing = [need for need in NEEDS.get(stage, ())
                           if row["stages"][need]["status"] not in NOT_FAILED]
                note = not_applicable(stage, scene.n_facets, map_kind, prior, options)
                if note:
                    entry = {"status": "n/a", "error": note}
                elif missing:
                    entry = {"status": "skipped", "error": f"needs {', '.join(missing)}"}
                elif stage in shared:
                    entry = {**shared[stage], "status": "shared", "measured": shared[stage]}
                else:
                    entry = run_stage(stage, size, cache, options, scene_name, map_kind, prior)
                    if stage in SHARED_STAGES and entry["status"] == "ok":
                        shared[stage] = entry
                row["stages"][stage] = entry
                peak = (f"   peak {entry['peak_mb']:.0f} MB" if entry["status"] == "ok"
                        else f"   {entry.get('error', '')}")
                print(f"  [{scene_name} {scene.n_facets} {map_kind} {prior}] {stage:<10} {_cell(entry):>10}{peak}",
                      flush=True)
            geodesics = row["stages"]["geodesics"]
            row.update(geodesic_stand_in=geodesics.get("stand_in"),
                       geodesic_per_source_s=geodesics.get("per_source_s"),
                       geodesic_extrapolated_s=geodesics.get("extrapolated_s"), geodesic_s=geodesics.get("measured_s"))
            rows.append(row)
        sizes = cache_sizes(cache)
        for row in rows:
            row["cache_mb"] = sizes  # every entry the size's rows wrote, per kind (the rows share the cache)
    return rows


def cache_sizes(cache: str) -> dict[str, float]:
    """MB on disk per cache kind (sub-folder) of ``cache``: the size of each precomputation's entries."""
    return {folder.name: sum(f.stat().st_size for f in folder.glob("*.npz")) / 1e6
            for folder in sorted(Path(cache).iterdir()) if folder.is_dir()}


def scale_row(size: int, options) -> dict:
    """The first row of :func:`scale_rows` for the tank (dense mGP where it fits)."""
    return scale_rows("tank", size, options)[0]


def _value(row: dict, stage: str, key: str):
    entry = row["stages"].get(stage, {})
    return entry.get(key) if entry.get("status") in ("ok", "shared") else None


SLOPES = {"geodesics (extrapolated)": ("geodesics", "extrapolated_s"), "geodesics (measured)":
          ("geodesics", "measured_s"), "prior": ("prior", "time_s"), "esdf": ("esdf", "time_s"),
          "library": ("library", "time_s"), "yaw_table": ("yaw_table", "time_s"), "P W P": ("objective", "setup_s"),
          "fast gain": ("objective", "fast_s"), "sequential Kalman": ("objective", "reference_s"),
          "replan": ("replan", "time_s"), "trial": ("trial", "time_s")}


def slopes(rows: list[dict]) -> dict:
    """Log-log slope of each cost (:data:`SLOPES`, and every stage's peak MB) against F: a least-squares fit
    of log cost on log F over every size where it was measured (cost ∝ F^slope), with the facet range."""
    keys = {**SLOPES, **{f"{stage} peak MB": (stage, "peak_mb") for stage in SCALE_STAGES}}
    out = {}
    for name, (stage, key) in keys.items():
        points = sorted((row["facets"], _value(row, stage, key)) for row in rows if _value(row, stage, key))
        if len(points) >= 2 and points[-1][0] > points[0][0]:
            f, c = np.log(np.array(points, dtype=float)).T
            out[name] = {"slope": float(np.polyfit(f, c, 1)[0]), "from_facets": points[0][0],
                         "to_facets": points[-1][0], "sizes": len(points)}
    return out


def series_slopes(rows: list[dict]) -> dict:
    """:func:`slopes` per series ``"scene/map/prior"`` (rows of one scene, backend and prior)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(f"{row.get('scene', 'tank')}/{row.get('map', 'dense')}/{row.get('prior', 'mgp')}",
                          []).append(row)
    return {name: slopes(members) for name, members in groups.items()}


def memory_fit(rows: list[dict], limit_gb: float) -> dict:
    """Per stage, peak RSS (MB) fitted as ``a + b F²`` (least squares over the sizes) and the largest F whose
    peak fits ``limit_gb``; ``binding`` is the stage that runs out first (usually ``largest_stage``, the
    largest peak at the largest size measured), ``largest_facets`` its F."""
    limit = limit_gb * 1024
    fits = {}
    for stage in SCALE_STAGES:
        points = np.array([(row["facets"], _value(row, stage, "peak_mb")) for row in rows
                           if _value(row, stage, "peak_mb")], dtype=float).reshape(-1, 2)
        if len(np.unique(points[:, 0])) < 2:
            continue
        (a, b), *_ = np.linalg.lstsq(np.column_stack([np.ones(len(points)), points[:, 0] ** 2]), points[:, 1],
                                     rcond=None)
        largest = float(np.sqrt((limit - a) / b)) if b > 0 and limit > a else None
        fits[stage] = {"a_mb": float(a), "b_mb_per_facet2": float(b), "largest_facets": largest}
    bounded = {stage: fit["largest_facets"] for stage, fit in fits.items() if fit["largest_facets"]}
    binding = min(bounded, key=bounded.get) if bounded else None
    last = max(rows, key=lambda row: row["facets"]) if rows else {"stages": {}}
    peaks = {stage: _value(last, stage, "peak_mb") or 0.0 for stage in last["stages"]}
    return {"limit_gb": limit_gb, "stages": fits, "binding": binding, "largest_facets": bounded.get(binding),
            "largest_stage": max(peaks, key=peaks.get) if peaks else None}


def scale(options, on_row=None) -> dict:
    """The scale curve: :func:`scale_row` per size, then slopes and the memory fit; ``on_row(partial)`` is
    called after each size (to save progress on runs of hours)."""
    out = {"sizes": list(options.sizes), "scenes": list(options.scenes), "maps": list(options.maps),
           "trial_budget": options.trial_budget, "exact_limit": options.exact_limit,
           "dense_limit": options.dense_limit, "lowrank_available": lowrank_available(),
           "rows": [], "slopes": {}, "series_slopes": {}, "memory_fit": {}, "failures": []}
    for scene_name in options.scenes:
        for size in options.sizes:
            out["rows"] += scale_rows(scene_name, size, options)
            dense_tank = [row for row in out["rows"] if row["map"] == "dense" and row["scene"] == scene_name]
            out["slopes"] = slopes([row for row in out["rows"] if row["map"] == "dense" and row["scene"] == "tank"])
            out["series_slopes"] = series_slopes(out["rows"])
            out["memory_fit"] = memory_fit(dense_tank, options.memory_gb)
            out["failures"] = [{"scene": row["scene"], "size": row["size"], "facets": row["facets"],
                                "map": row["map"], "stage": stage, "status": entry["status"],
                                "error": entry.get("error", "")} for row in out["rows"]
                               for stage, entry in row["stages"].items() if entry["status"] not in NOT_FAILED]
            if on_row is not None:
                on_row(out)
    return out


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds < 1:
        return f"{seconds * 1e3:.1f} ms" if seconds < 0.01 else f"{seconds * 1e3:.0f} ms"
    if seconds < 120:
        return f"{seconds:.1f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def _status(entry: dict) -> str:
    """What a table shows for a stage that did not finish: FAILED, KILLED, skipped or n/a."""
    status = entry.get("status", "-")
    return status if status in ("skipped", "n/a") else status.upper()


def _cell(entry: dict) -> str:
    """A stage's time, ``*`` if extrapolated, ``=`` if shared with the size's first row, or its status."""
    if entry.get("status") not in ("ok", "shared"):
        return _status(entry)
    mark = "*" if entry.get("extrapolated") else "=" if entry.get("status") == "shared" else ""
    return _duration(entry.get("time_s")) + mark


def _megabytes(entry: dict) -> str:
    return f"{entry['peak_mb']:.0f}" if entry.get("status") in ("ok", "shared") else _status(entry)


def _table(title: str, columns: list[tuple[str, int]], rows: list[list[str]]) -> None:
    print(title)
    print("".join(f"{name:>{width}}" for name, width in columns))
    for row in rows:
        print("".join(f"{cell:>{width}}" for cell, (_, width) in zip(row, columns, strict=True)))


def report_scale(result: dict) -> None:
    """Print the scale curve: times, peak memory, geodesic extrapolation, objective, replan and trial
    details, profile shares, slopes, memory projection and failures."""
    rows = result["rows"]
    head = [("scene", 9), ("facets", 8), ("map", 8), ("prior", 9)]
    lead = [[row.get("scene", "tank"), str(row["facets"]), row.get("map", "dense"), row.get("prior", "mgp")]
            for row in rows]
    names = {"objective": "gain"}
    _table(f"scale curve (one process per stage, 1 BLAS thread; trials of {result['trial_budget']:g} s); wall time",
           head + [("scene", 9)] + [(names.get(s, s), 11) for s in SCALE_STAGES],
           [lead[i] + [_duration(row.get("scene_s"))] + [_cell(row["stages"][s]) for s in SCALE_STAGES]
            for i, row in enumerate(rows)])
    print("  * extrapolated (geodesics: exact MMP from a sample of sources × F); = shared with the size's first row")
    if any(row["geodesic_stand_in"] for row in rows):
        print(f"  above {result['exact_limit']} facets where geodesic.method=auto takes exact MMP, the later stages"
              " ran on a graph stand-in for d_g (geodesic_stand_in), not on exact geodesics")
    printed = set()
    for row in rows:
        size = (row.get("scene", "tank"), row["facets"])
        if row.get("cache_mb") and size not in printed:
            printed.add(size)
            print(f"  cache entries, {size[0]} {size[1]} facets (MB): "
                  + ", ".join(f"{kind} {mb:.1f}" for kind, mb in row["cache_mb"].items()))
    if not result.get("lowrank_available", True):
        print("  map=lowrank: ipp.map.lowrank is not in this checkout, no low-rank rows")
    _table("peak RSS per stage (MB; each stage alone in a fresh process, imports included)",
           head + [(names.get(s, s), 11) for s in SCALE_STAGES],
           [lead[i] + [_megabytes(row["stages"][s]) for s in SCALE_STAGES] for i, row in enumerate(rows)])
    _report_details(rows, head, lead)
    span = None

    def growth_of(name: str, entry: dict) -> str:  # the facet range where it differs from the whole curve's
        other = (entry["from_facets"], entry["to_facets"])
        return f"{name} ∝ F^{entry['slope']:.1f}" + (f" ({other[0]}–{other[1]})" if other != span else "")

    for series, fitted in (result.get("series_slopes") or {"tank/dense/mgp": result["slopes"]}).items():
        members = [row["facets"] for row in rows
                   if f"{row.get('scene', 'tank')}/{row.get('map', 'dense')}/{row.get('prior', 'mgp')}" == series]
        span = (min(members), max(members)) if members else None
        growth = [growth_of(name, entry) for name, entry in fitted.items() if "peak" not in name]
        print(f"growth with F, {series} (log-log least-squares slope): " + (", ".join(growth) or "needs two sizes"))
    fit = result["memory_fit"]
    if fit.get("largest_facets"):
        stage = fit["stages"][fit["binding"]]
        print(f"largest tank in {fit['limit_gb']:g} GB ≈ {fit['largest_facets']:.0f} facets (peak stage: "
              f"{fit['binding']}, fitted {stage['a_mb']:.0f} MB + {stage['b_mb_per_facet2'] * 1e6:.2f} MB × (F/1000)²;"
              f" largest peak measured: {fit['largest_stage']})")
    else:
        print(f"largest tank in {fit.get('limit_gb', 24):g} GB: not projected (needs peaks growing with F at two "
              "sizes)")
    for failure in result["failures"]:
        print(f"  {failure.get('scene', 'tank')} {failure['facets']} facets {failure.get('map', 'dense')}, "
              f"{failure['stage']}: {failure['status']}: {failure['error']}")


def _report_details(rows: list[dict], head: list, lead: list) -> None:
    """The per-stage detail tables of :func:`report_scale`."""
    def stage(row, name, key, form=_duration):
        value = _value(row, name, key)
        return "-" if value is None else form(value)

    def error(row):
        measured, extrapolated = row["geodesic_s"], row["geodesic_extrapolated_s"]
        return f"{extrapolated / measured - 1:+.0%}" if measured and extrapolated else "-"

    _table("geodesics: exact MMP per source, extrapolated to all F sources, and measured in full; the heat "
           "method per source (with its factorisation) and in full", head + [
        ("per source", 12), ("extrapolated", 14), ("measured", 11), ("error", 8), ("heat/src", 10),
        ("heat full", 11), ("stand-in", 10)],
        [lead[i] + [stage(row, "geodesics", "per_source_s"), stage(row, "geodesics", "extrapolated_s"),
                    stage(row, "geodesics", "measured_s"), error(row), stage(row, "geodesics", "heat_per_source_s"),
                    stage(row, "geodesics", "heat_s"), "yes" if row["geodesic_stand_in"] else "no"]
         for i, row in enumerate(rows)])
    _table("objective (per evaluation), replan (P W P formed before) and trial", head + [
        ("P W P", 10), ("fast gain", 11), ("Kalman", 10), ("speedup", 9), ("max rel", 9), ("replan", 10),
        ("greedy", 10), ("CMA-ES", 10), ("evals", 7), ("trial", 10), ("images", 8), ("replans", 8)],
        [lead[i] + [stage(row, "objective", "setup_s"), stage(row, "objective", "fast_s"),
                    stage(row, "objective", "reference_s"), stage(row, "objective", "speedup", "{:.0f}x".format),
                    stage(row, "objective", "max_rel_diff", "{:.0e}".format), stage(row, "replan", "time_s"),
                    stage(row, "replan", "greedy_s"), stage(row, "replan", "cmaes_s"),
                    stage(row, "replan", "evaluations", str), stage(row, "trial", "time_s"),
                    stage(row, "trial", "images", str), stage(row, "trial", "replans", str)]
         for i, row in enumerate(rows)])
    _table("low-rank vs dense, same prior, same coverage flight (stage compare)", head + [
        ("max |ΔTr|/Tr", 14), ("final", 10), ("max |ΔRMSE|", 13), ("final", 10), ("low-rank", 10), ("dense", 10)],
        [lead[i] + [stage(row, "compare", "max_trace_rel_diff", "{:.1e}".format),
                    stage(row, "compare", "final_trace_rel_diff", "{:.1e}".format),
                    stage(row, "compare", "max_rmse_diff", "{:.1e}".format),
                    stage(row, "compare", "final_rmse_diff", "{:+.1e}".format), stage(row, "compare", "time_s"),
                    stage(row, "compare", "dense_s")] for i, row in enumerate(rows)])
    groups = (*PROFILE_GROUPS, "cmaes", "other")
    _table("where a trial's time goes (cProfile shares of run_mission)", head + [(g, 13) for g in groups],
           [lead[i] + [stage(row, "profile", "shares", lambda shares, g=g: f"{shares[g]:.0%}") for g in groups]
            for i, row in enumerate(rows)])


# ---------------------------------------------------------------------------------------------------------
# Geodesics at scale: the heat method against exact MMP and the cylinder's closed form
# ---------------------------------------------------------------------------------------------------------

HEAT_ERROR_SOURCES = 100  # random source facets per mesh: rows of both methods to every facet


def _relative(approx: np.ndarray, reference: np.ndarray) -> dict:
    """Mean and max of |approx − reference| / reference over pairs with reference > 0 (not the source)."""
    keep = reference > 0
    error = np.abs(approx[keep] - reference[keep]) / reference[keep]
    return {"pairs": int(keep.sum()), "mean": float(error.mean()), "max": float(error.max()),
            "p99": float(np.quantile(error, 0.99))}


def cylinder_side_pairs(scene, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Side facets of a ``cylinder_tank`` and the smooth cylinder's distance between the centres ``sources``
    and them, hypot(r·Δθ, Δz), with a mask of the pairs where that unrolled segment is the true geodesic
    (shorter than 0.9 × any path over a rim: tests/test_geodesic.py derives the bound).

    Returns: side (S',) facet ids, unrolled (len(sources), S') metres with NaN where not the geodesic."""
    radius, height = scene.info["radius"], scene.info["height"]
    centres = scene.centers
    z = centres[:, 2]
    side = np.flatnonzero((np.abs(scene.normals[:, 2]) < 0.2) & (z > 0) & (z < height))
    theta = np.arctan2(centres[:, 1], centres[:, 0])
    dtheta = np.abs(theta[sources, None] - theta[None, side])
    dtheta = np.minimum(dtheta, 2 * np.pi - dtheta)
    unrolled = np.hypot(radius * dtheta, z[sources, None] - z[None, side])
    via_caps = np.minimum(z[sources, None] + z[None, side], 2 * height - z[sources, None] - z[None, side])
    return side, np.where(unrolled < 0.9 * via_caps, unrolled, np.nan)


def heat_errors(sizes=(2190, 8000), airliner_facets: int = 3616, n_sources: int = HEAT_ERROR_SOURCES) -> dict:
    """Relative error of ``geodesic.method=heat`` against exact MMP (tank and airliner at the paper's
    sizes) and of both against the cylinder's closed form on the tank's side, from ``n_sources`` random
    facets (seed 0) to every facet; per-source times of both methods (one process)."""
    from ipp.geodesic import distances_from
    from ipp.scenes import airliner, cylinder_tank

    out = {"n_sources": n_sources, "meshes": []}
    scenes = [("tank", cylinder_tank(facets=size)) for size in sizes] + [("airliner", airliner(facets=airliner_facets))]
    for name, scene in scenes:
        sources = np.random.default_rng(0).choice(scene.n_facets, n_sources, replace=False)
        heat_s, heat = once(lambda s=scene, src=sources: distances_from(s, src, method="heat"))
        row = {"scene": name, "facets": scene.n_facets, "heat_per_source_s": heat_s / n_sources}
        exact_sources = sources if scene.n_facets <= 4000 else sources[:20]  # MMP: 0.1–1 s per source
        exact_s, exact = once(lambda s=scene, src=exact_sources: distances_from(s, src, method="exact"))
        row["exact_per_source_s"] = exact_s / len(exact_sources)
        row["heat_vs_exact"] = _relative(heat[:len(exact_sources)], exact)
        if name == "tank":
            side, unrolled = cylinder_side_pairs(scene, exact_sources)
            keep = np.isfinite(unrolled)
            row["heat_vs_cylinder"] = _relative(heat[:len(exact_sources)][:, side][keep], unrolled[keep])
            row["exact_vs_cylinder"] = _relative(exact[:, side][keep], unrolled[keep])
        out["meshes"].append(row)
        print(f"  {name} {scene.n_facets}: " + ", ".join(
            f"{key} mean {row[key]['mean']:.2%} max {row[key]['max']:.2%}" for key in
            ("heat_vs_exact", "heat_vs_cylinder", "exact_vs_cylinder") if key in row)
            + f"; per source: heat {row['heat_per_source_s'] * 1e3:.1f} ms, "
            f"exact {row['exact_per_source_s'] * 1e3:.0f} ms",
            flush=True)
    return out


def report_heat_errors(result: dict) -> None:
    """Print :func:`heat_errors` as a table."""
    rows = []
    for row in result["meshes"]:
        cells = [row["scene"], str(row["facets"])]
        for key in ("heat_vs_exact", "heat_vs_cylinder", "exact_vs_cylinder"):
            entry = row.get(key)
            cells += ["-", "-"] if entry is None else [f"{entry['mean']:.2%}", f"{entry['max']:.2%}"]
        cells += [f"{row['heat_per_source_s'] * 1e3:.1f} ms", _duration(row["exact_per_source_s"])]
        rows.append(cells)
    _table(f"geodesics: heat method vs exact MMP and the cylinder's closed form ({result['n_sources']} sources,"
           " relative error)", [("scene", 9), ("facets", 8), ("heat/MMP mean", 15), ("max", 8),
                                ("heat/cyl mean", 15), ("max", 8), ("MMP/cyl mean", 14), ("max", 8),
                                ("heat/src", 10), ("MMP/src", 10)], rows)
