"""Scale curve of ``python -m ipp.bench --full``: every stage of a trial on tanks of growing size, each stage
in its own process (wall time and peak RSS), the growth of each cost with F and a memory projection."""

from __future__ import annotations

import json
import sys
import tempfile
from functools import partial
from pathlib import Path

import numpy as np

from ipp.bench import interleaved_times, max_relative_difference, median_time, once, one_blas_thread, write_json
from ipp.bench.workload import fused_gain, routes, visibility

SCALE_STAGES = ("geodesics", "prior", "esdf", "library", "yaw_table", "objective", "replan", "trial", "profile")
_WORLD = ("prior", "library", "yaw_table")
NEEDS = {"prior": ("geodesics",), "library": ("esdf",), "yaw_table": ("esdf",), "objective": _WORLD,
         "replan": _WORLD, "trial": _WORLD, "profile": _WORLD}
"""Stages a stage reads from the size's cache: if one did not finish, the stage is skipped."""

GEODESIC_SAMPLE = 24  # sources timed at every size; MMP from one source is one independent propagation
OBJECTIVE_TRAJECTORIES, REFERENCE_TRAJECTORIES = 20, 3
PROFILE_GROUPS = {  # share of the trial's time: (function name, file it is defined in)
    "pwp": ("_gram", "ipp/map/dense.py"),  # P W P formation, on the first replan (GaussianMap.cov_squared)
    "fusion": ("fuse", "ipp/map/dense.py"),
    "gain": ("__call__", "ipp/map/dense.py"),  # InformationGain.__call__
    "visibility": ("views", "ipp/sensors.py"),  # Camera.views
    "trajectories": ("through", "ipp/trajectory.py"),
    "collision": ("__call__", "ipp/geometry.py"),  # ESDF.__call__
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
    """Exact MMP from a fixed sample of 24 facets (per-source time, extrapolated × F); the full exact
    ``facet_distances`` up to ``exact_limit`` facets, above it a graph stand-in stored for later stages.
    All on one core (a cold cache in a sweep spreads the sources over every core instead)."""
    from ipp.geodesic import distances_from, facet_distances

    sources = np.random.default_rng(0).choice(scene.n_facets, GEODESIC_SAMPLE, replace=False)
    sample_s, _ = once(lambda: distances_from(scene, sources))
    per_source = sample_s / GEODESIC_SAMPLE
    out = {"per_source_s": per_source, "extrapolated_s": per_source * scene.n_facets, "sample": GEODESIC_SAMPLE}
    if options.facets <= options.exact_limit:
        # one process, like the sample and every other stage: the extrapolation is checked like for like
        out["measured_s"] = once(lambda: facet_distances(scene, cache=options.cache, n_jobs=1))[0]
        out.update(time_s=out["measured_s"], stand_in=False, extrapolated=False)
    else:
        out["stand_in_s"] = once(lambda: write_stand_in(scene, options.cache))[0]
        out.update(time_s=out["extrapolated_s"], stand_in=True, extrapolated=True)
    out["cached_s"] = once(lambda: facet_distances(scene, cache=options.cache))[0]  # reading it back
    return out


def stage_prior(scene, options) -> dict:
    """``mgp`` cold after the geodesics: reading d_g from the cache, the Matérn kernel, the nearest-PSD
    eigendecomposition, storing the repaired matrix."""
    from ipp.priors import mgp

    _require_distances(scene, options.cache)
    seconds, prior = once(lambda: mgp(scene, cache=options.cache))
    return {"time_s": seconds, "min_eigenvalue": prior.min_eigenvalue, "correction": prior.correction}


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
    """The world and the mGP prior of ``scene`` from the size's cache (built by the earlier stages)."""
    from ipp.planners import World
    from ipp.priors import mgp

    _require_distances(scene, options.cache)
    return World.build(scene, cache=options.cache), mgp(scene, cache=options.cache)


def _world_and_map(scene, options):
    """The world and a fresh map of the mGP prior (the prior itself dropped: one F×F fewer in the peak)."""
    from ipp.map import GaussianMap

    world, prior = _world_and_prior(scene, options)
    return world, GaussianMap.from_prior(prior, scene.mapped)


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
        return [fused_gain(gmap, v, r) for v, r in pairs]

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
    pwp_s, _ = once(lambda: gmap.cov_squared)
    planner = InformativePlanner()
    seconds, _ = once(lambda: planner.plan(world, gmap, scene.start, 0.0, options.trial_budget,
                                           np.random.default_rng(1)))
    report = planner.report
    return {"time_s": seconds, "pwp_s": pwp_s, "greedy_s": report.greedy_s, "cmaes_s": report.cmaes_s,
            "evaluations": report.evaluations, "chosen": report.chosen}


def _mission(scene, options):
    """A function flying one ipp mission of ``trial_budget`` s on the heat field of seed 0."""
    from ipp.fields import heat
    from ipp.mission import run_mission
    from ipp.planners import InformativePlanner

    world, prior = _world_and_prior(scene, options)
    truth = heat(scene, 0)
    return lambda: run_mission(world, InformativePlanner(), prior, truth, options.trial_budget,
                               np.random.default_rng(1), np.random.default_rng(2))


def stage_trial(scene, options) -> dict:
    """One ``run_mission`` with the ipp planner: wall time, images taken, replans."""
    seconds, result = once(_mission(scene, options))
    return {"time_s": seconds, "images": len(result.records), "replans": int(result.records[-1]["replan"])}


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
                          if name == function and _in_file(file, suffix))
               for group, (function, suffix) in PROFILE_GROUPS.items()}
    seconds["cmaes"] = sum(edge[3] for (file, _, _), entry in stats.items() if _in_package(file, "cma")
                           for caller, edge in entry[4].items() if _in_package(caller[0], "ipp"))
    shares = {group: value / total for group, value in seconds.items()}
    shares["other"] = max(0.0, 1.0 - sum(shares.values()))
    return shares


STAGE_FUNCTIONS = {"geodesics": stage_geodesics, "prior": stage_prior, "esdf": stage_esdf,
                   "library": stage_library, "yaw_table": stage_yaw_table, "objective": stage_objective,
                   "replan": stage_replan, "trial": stage_trial, "profile": stage_profile}


def stage_main(args) -> int:
    """Child process: run one stage on ``cylinder_tank(facets=args.facets)``, write its metrics and this
    process's peak RSS (imports + scene + stage) to ``args.result`` as JSON; 1 if the stage raised."""
    from ipp.scenes import cylinder_tank

    baseline = _peak_mb()
    with one_blas_thread():
        try:
            out = {"status": "ok", **STAGE_FUNCTIONS[args.stage](cylinder_tank(facets=args.facets), args)}
        except Exception as error:  # MemoryError included: report it, and the parent goes on
            out = {"status": "failed", "error": f"{type(error).__name__}: {error}"}
    out.update(peak_mb=_peak_mb(), baseline_mb=baseline)
    write_json(args.result, out)
    return 0 if out["status"] == "ok" else 1


def _child_env() -> dict:
    """The environment of a stage child: one BLAS/OpenMP thread, and this checkout's ``ipp`` first."""
    import os

    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    root = str(Path(__file__).resolve().parents[2])  # the checkout holding ipp/
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return env


def run_stage(stage: str, size: int, cache: str, options) -> dict:
    """Run ``stage`` for the ``size``-facet tank in a fresh interpreter (so its peak RSS is its own); a child
    that raises, is killed (e.g. by the OOM killer) or exits without a result is reported, not raised."""
    import subprocess

    result = Path(cache) / f"_{stage}.json"
    command = [sys.executable, "-m", "ipp.bench", "--stage", stage, "--facets", str(size), "--cache", cache,
               "--result", str(result), "--trial-budget", str(options.trial_budget),
               "--exact-limit", str(options.exact_limit), "--repeats", str(options.repeats)]
    done = subprocess.run(command, capture_output=True, text=True, env=_child_env(), check=False)
    if result.exists():
        return json.loads(result.read_text())
    tail = "".join(f": {line}" for line in done.stderr.strip().splitlines()[-3:])
    if done.returncode < 0:
        likely = " (SIGKILL: out of memory?)" if done.returncode == -9 else ""
        return {"status": "killed", "error": f"signal {-done.returncode}{likely}{tail}"}
    return {"status": "failed", "error": f"exit status {done.returncode} without a result{tail}"}


def scale_row(size: int, options) -> dict:
    """Every stage for ``cylinder_tank(facets=size)``, one child each, sharing a temporary cache (removed
    after; the user's cache is never read or written). Prints a line per stage as it finishes."""
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=size)
    row = {"size": size, "facets": scene.n_facets, "mapped": int(scene.mapped.sum()), "stages": {}}
    with tempfile.TemporaryDirectory(prefix=f"ipp-bench-{size}-") as cache:
        for stage in SCALE_STAGES:
            missing = [need for need in NEEDS.get(stage, ()) if row["stages"][need]["status"] != "ok"]
            row["stages"][stage] = ({"status": "skipped", "error": f"needs {', '.join(missing)}"} if missing
                                    else run_stage(stage, size, cache, options))
            entry = row["stages"][stage]
            peak = f"   peak {entry['peak_mb']:.0f} MB" if entry["status"] == "ok" else f"   {entry.get('error', '')}"
            print(f"  [{scene.n_facets} facets] {stage:<10} {_cell(entry):>10}{peak}", flush=True)
    geodesics = row["stages"]["geodesics"]
    row.update(geodesic_stand_in=geodesics.get("stand_in"), geodesic_per_source_s=geodesics.get("per_source_s"),
               geodesic_extrapolated_s=geodesics.get("extrapolated_s"), geodesic_s=geodesics.get("measured_s"))
    return row


def _value(row: dict, stage: str, key: str):
    entry = row["stages"].get(stage, {})
    return entry.get(key) if entry.get("status") == "ok" else None


SLOPES = {"geodesics (extrapolated)": ("geodesics", "extrapolated_s"), "geodesics (measured)":
          ("geodesics", "measured_s"), "prior": ("prior", "time_s"), "esdf": ("esdf", "time_s"),
          "library": ("library", "time_s"), "yaw_table": ("yaw_table", "time_s"), "P W P": ("objective", "setup_s"),
          "fast gain": ("objective", "fast_s"), "sequential Kalman": ("objective", "reference_s"),
          "replan": ("replan", "time_s"), "trial": ("trial", "time_s")}


def slopes(rows: list[dict]) -> dict:
    """Log-log slope of each cost (:data:`SLOPES`, and every stage's peak MB) against F between the smallest
    and the largest tank where it was measured: cost ∝ F^slope."""
    keys = {**SLOPES, **{f"{stage} peak MB": (stage, "peak_mb") for stage in SCALE_STAGES}}
    out = {}
    for name, (stage, key) in keys.items():
        points = sorted((row["facets"], _value(row, stage, key)) for row in rows if _value(row, stage, key))
        if len(points) >= 2 and points[-1][0] > points[0][0]:
            (f0, c0), (f1, c1) = points[0], points[-1]
            out[name] = {"slope": float(np.log(c1 / c0) / np.log(f1 / f0)), "from_facets": f0, "to_facets": f1}
    return out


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
    out = {"sizes": list(options.sizes), "trial_budget": options.trial_budget, "exact_limit": options.exact_limit,
           "rows": [], "slopes": {}, "memory_fit": {}, "failures": []}
    for size in options.sizes:
        out["rows"].append(scale_row(size, options))
        out["slopes"], out["memory_fit"] = slopes(out["rows"]), memory_fit(out["rows"], options.memory_gb)
        out["failures"] = [{"size": row["size"], "facets": row["facets"], "stage": stage, "status": entry["status"],
                            "error": entry.get("error", "")} for row in out["rows"]
                           for stage, entry in row["stages"].items() if entry["status"] != "ok"]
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
    """What a table shows for a stage that did not finish: FAILED, KILLED or skipped."""
    status = entry.get("status", "-")
    return status if status == "skipped" else status.upper()


def _cell(entry: dict) -> str:
    """A stage's time, ``*`` if extrapolated, or its status."""
    if entry.get("status") != "ok":
        return _status(entry)
    return _duration(entry.get("time_s")) + ("*" if entry.get("extrapolated") else "")


def _megabytes(entry: dict) -> str:
    return f"{entry['peak_mb']:.0f}" if entry.get("status") == "ok" else _status(entry)


def _table(title: str, columns: list[tuple[str, int]], rows: list[list[str]]) -> None:
    print(title)
    print("".join(f"{name:>{width}}" for name, width in columns))
    for row in rows:
        print("".join(f"{cell:>{width}}" for cell, (_, width) in zip(row, columns, strict=True)))


def report_scale(result: dict) -> None:
    """Print the scale curve: times, peak memory, geodesic extrapolation, objective, replan and trial
    details, profile shares, slopes, memory projection and failures."""
    rows = result["rows"]
    head = [("size", 7), ("facets", 8)]
    lead = [[str(row["size"]), str(row["facets"])] for row in rows]
    names = {"objective": "P W P"}
    _table(f"scale curve, cylinder tank (one process per stage, 1 BLAS thread; trials of {result['trial_budget']:g}"
           " s); wall time", head + [(names.get(s, s), 11) for s in SCALE_STAGES],
           [lead[i] + [_cell(row["stages"][s]) for s in SCALE_STAGES] for i, row in enumerate(rows)])
    if any(row["geodesic_stand_in"] for row in rows):
        print(f"  * extrapolated from {GEODESIC_SAMPLE} MMP sources × F; above {result['exact_limit']} facets the"
              " later stages ran on a graph stand-in for d_g (geodesic_stand_in), not on exact geodesics")
    _table("peak RSS per stage (MB; each stage alone in a fresh process, imports included)",
           head + [(names.get(s, s), 11) for s in SCALE_STAGES],
           [lead[i] + [_megabytes(row["stages"][s]) for s in SCALE_STAGES] for i, row in enumerate(rows)])
    _report_details(rows, head, lead)
    span = (rows[0]["facets"], rows[-1]["facets"]) if rows else None

    def growth_of(name: str, entry: dict) -> str:  # the facet range where it differs from the whole curve's
        other = (entry["from_facets"], entry["to_facets"])
        return f"{name} ∝ F^{entry['slope']:.1f}" + (f" ({other[0]}–{other[1]})" if other != span else "")

    growth = [growth_of(name, entry) for name, entry in result["slopes"].items() if "peak" not in name]
    print("growth with F (log-log slope, smallest to largest tank): " + (", ".join(growth) or "needs two sizes"))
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
        print(f"  {failure['facets']} facets, {failure['stage']}: {failure['status']}: {failure['error']}")


def _report_details(rows: list[dict], head: list, lead: list) -> None:
    def stage(row, name, key, form=_duration):
        value = _value(row, name, key)
        return "-" if value is None else form(value)

    def error(row):
        measured, extrapolated = row["geodesic_s"], row["geodesic_extrapolated_s"]
        return f"{extrapolated / measured - 1:+.0%}" if measured and extrapolated else "-"

    _table("geodesics: exact MMP per source, extrapolated to all F sources, and measured in full", head + [
        ("per source", 12), ("extrapolated", 14), ("measured", 11), ("error", 8), ("stand-in", 10)],
        [lead[i] + [stage(row, "geodesics", "per_source_s"), stage(row, "geodesics", "extrapolated_s"),
                    stage(row, "geodesics", "measured_s"), error(row),
                    "yes" if row["geodesic_stand_in"] else "no"] for i, row in enumerate(rows)])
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
    groups = (*PROFILE_GROUPS, "cmaes", "other")
    _table("where a trial's time goes (cProfile shares of run_mission)", head + [(g, 13) for g in groups],
           [lead[i] + [stage(row, "profile", "shares", lambda shares, g=g: f"{shares[g]:.0%}") for g in groups]
            for i, row in enumerate(rows)])
