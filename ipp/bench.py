"""Benchmarks: ``python -m ipp.bench --out DIR`` prints timings side by side and writes ``DIR/bench.json``.

Timings are medians over repeats (machines here are noisy); cold precomputations run once into a fresh
temporary cache. Nothing here is a test: the numbers are for the closing notes and the README.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def median_time(function, repeats: int) -> float:
    """Median wall time in seconds of ``repeats`` calls of ``function()``."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def once(function) -> tuple[float, object]:
    started = time.perf_counter()
    result = function()
    return time.perf_counter() - started, result


def foundation(facets: int, repeats: int) -> dict:
    """Tank geodesics + mGP prior cold and from cache; one 300-facet fusion into the tank map."""
    from ipp.geodesic import facet_distances
    from ipp.mapping import GaussianMap
    from ipp.priors import mgp
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=facets)
    with tempfile.TemporaryDirectory() as cache:
        geodesic_cold, _ = once(lambda: facet_distances(scene, cache=cache))
        prior_cold, prior = once(lambda: mgp(scene, cache=cache))
        geodesic_cached = median_time(lambda: facet_distances(scene, cache=cache), repeats)
        prior_cached = median_time(lambda: mgp(scene, cache=cache), repeats)
    rng = np.random.default_rng(0)
    base = GaussianMap.from_prior(prior, scene.mapped)
    facets_seen = rng.choice(scene.n_facets, 300, replace=False)
    values, noise = rng.uniform(0, 1, 300), rng.uniform(0.0165, 0.04, 300)
    maps = [base.copy() for _ in range(repeats)]
    fuse = median_time(lambda: maps.pop().fuse(facets_seen, values, noise), repeats)
    return {
        "facets": scene.n_facets,
        "geodesic_cold_s": geodesic_cold,
        "geodesic_cached_s": geodesic_cached,
        "mgp_cold_s": prior_cold,
        "mgp_cached_s": prior_cached,
        "fuse_300_s": fuse,
        "mgp_min_eigenvalue": prior.min_eigenvalue,
        "mgp_correction": prior.correction,
    }


def _random_poses(scene, rng, count: int) -> np.ndarray:
    """(count, 4) poses 3–7 m off the surface, looking roughly at it (as planning evaluates)."""
    from ipp.viewpoints import build_library

    library = build_library(scene)
    base = library.poses[rng.integers(0, len(library), count)]
    jitter = np.column_stack([rng.normal(0, 1.0, (count, 3)), rng.normal(0, 0.3, count)])
    return base + jitter


def sensing(repeats: int) -> dict:
    """Visibility of 1 and 1000 poses (occlusion on / off), ESDF build and library build, cold and cached."""
    from ipp.geometry import ESDF
    from ipp.scenes import airliner, cylinder_tank
    from ipp.sensors import Camera
    from ipp.viewpoints import build_library

    rows = {}
    for make in (cylinder_tank, airliner):
        scene = make()
        row = {"facets": scene.n_facets}
        with tempfile.TemporaryDirectory() as cache:
            build_esdf = partial(ESDF.build, scene, directory=cache)
            row["esdf_cold_s"], esdf = once(build_esdf)
            row["esdf_cached_s"] = median_time(build_esdf, repeats)
            build = partial(build_library, scene, esdf=esdf, directory=cache)
            row["library_cold_s"], library = once(build)
            row["library_cached_s"] = median_time(build, repeats)
            row["library_poses"] = len(library)
        poses = _random_poses(scene, np.random.default_rng(0), 1000)
        scene.mesh.ray.intersects_any(np.zeros((1, 3)), np.ones((1, 3)))  # build the ray engine once
        for occlusion in (True, False):
            camera = Camera(occlusion=occlusion)
            tag = "occluded" if occlusion else "unoccluded"
            row[f"visible_1_{tag}_s"] = median_time(partial(camera.visible, scene, poses[0]), 20 * repeats)
            row[f"visible_1000_{tag}_s"] = median_time(partial(camera.views, scene, poses), repeats)
        rows[scene.name] = row
    return rows


def _sequential_gain(gmap, camera, scene, poses) -> float:
    """The authors' method: one full covariance update (Eq. 4) per image on a copy of the map."""
    posterior = gmap.copy()
    for pose in poses:
        facets, distances = camera.views(scene, pose[None])[0]
        posterior.fuse_covariance(facets, camera.noise_var(distances))
    return gmap.trace() - posterior.trace()


def planning(facets: int, repeats: int, trajectories: int = 20) -> dict:
    """Objective fast vs sequential reference on the same trajectories; greedy, replan, one trial each."""
    from ipp.fields import heat
    from ipp.mapping import GaussianMap
    from ipp.mission import run_mission
    from ipp.planners import PLANNERS, InformativePlanner, Objective, World
    from ipp.priors import mgp
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=facets)
    world, prior = World.build(scene), mgp(scene)
    gmap = GaussianMap.from_prior(prior, scene.mapped)
    rng = np.random.default_rng(0)
    routes = [np.vstack([scene.start, world.library.poses[rng.choice(len(world.library), 3, replace=False)]])
              for _ in range(trajectories)]
    paths = [world.trajectory(route) for route in routes]
    setup_s, objective = once(lambda: Objective(world, gmap, 0.0, 120.0, 100.0))
    images = [objective.images(path) for path in paths]
    fast = [objective.information(poses) for poses in images]
    fast_s = median_time(lambda: [objective.information(poses) for poses in images], repeats) / trajectories
    reference_s, reference = once(lambda: [_sequential_gain(gmap, world.camera, scene, poses) for poses in images])
    reference_s /= trajectories
    max_rel = max(abs(a - b) / abs(b) for a, b in zip(fast, reference, strict=True))
    planner = InformativePlanner()
    greedy_s = median_time(lambda: planner.greedy(world, objective, scene.start), repeats)
    replan_s = median_time(lambda: planner.plan(world, gmap, scene.start, 0.0, 120.0, np.random.default_rng(1)),
                           max(1, repeats // 2))
    truth = heat(scene, 0)
    trial_s = {name: once(lambda make=make: run_mission(world, make(), prior, truth, 120.0, np.random.default_rng(1),
                                                       np.random.default_rng(2)))[0]
               for name, make in PLANNERS.items()}
    return {"facets": scene.n_facets, "trajectories": trajectories, "images_per_trajectory": float(np.mean(
        [len(poses) for poses in images])), "setup_s": setup_s, "fast_s": fast_s, "reference_s": reference_s,
        "speedup": reference_s / fast_s, "speedup_with_setup": reference_s / (fast_s + setup_s / 450),
        "max_rel_diff": max_rel, "greedy_s": greedy_s, "replan_s": replan_s, "trial_s": trial_s}


def report(results: dict) -> None:
    f = results["foundation"]
    print(f"tank, {f['facets']} facets")
    print(f"  geodesics   cold {f['geodesic_cold_s']:8.2f} s   cached {f['geodesic_cached_s'] * 1e3:8.1f} ms   "
          f"ratio {f['geodesic_cold_s'] / f['geodesic_cached_s']:8.0f}x")
    print(f"  mGP prior   cold {f['mgp_cold_s']:8.2f} s   cached {f['mgp_cached_s'] * 1e3:8.1f} ms   "
          f"ratio {f['mgp_cold_s'] / f['mgp_cached_s']:8.0f}x   (after the geodesics)")
    print(f"  fuse 300 facets into the map: {f['fuse_300_s'] * 1e3:.1f} ms (median)")
    print(f"  mGP min eigenvalue before repair {f['mgp_min_eigenvalue']:.3e}, correction {f['mgp_correction']:.3e}")
    print(f"{'scene':<10}{'ESDF cold':>11}{'cached':>9}{'library cold':>14}{'cached':>9}{'poses':>7}"
          f"{'1 pose occl':>13}{'no occl':>9}{'1000 occl':>11}{'no occl':>9}")
    for name, r in results["sensing"].items():
        print(f"{name:<10}{r['esdf_cold_s']:>10.2f}s{r['esdf_cached_s'] * 1e3:>7.1f}ms"
              f"{r['library_cold_s']:>13.2f}s{r['library_cached_s'] * 1e3:>7.1f}ms{r['library_poses']:>7d}"
              f"{r['visible_1_occluded_s'] * 1e3:>11.2f}ms{r['visible_1_unoccluded_s'] * 1e3:>7.2f}ms"
              f"{r['visible_1000_occluded_s'] * 1e3:>9.1f}ms{r['visible_1000_unoccluded_s'] * 1e3:>7.1f}ms")
    for name, r in results["sensing"].items():
        occlusion = r["visible_1000_occluded_s"] / r["visible_1000_unoccluded_s"]
        batch = r["visible_1000_occluded_s"] / r["visible_1_occluded_s"]
        print(f"  {name}: occlusion costs {occlusion:.2f}x for 1000 poses; 1000 poses batched cost {batch:.0f}x one")
    o = results["objective"]
    print(f"objective on the tank ({o['facets']} facets, {o['trajectories']} trajectories, "
          f"{o['images_per_trajectory']:.1f} images each):")
    print(f"  fast gain {o['fast_s'] * 1e3:8.2f} ms   sequential Kalman {o['reference_s'] * 1e3:8.1f} ms   "
          f"speedup {o['speedup']:6.0f}x ({o['speedup_with_setup']:.0f}x with P W P ({o['setup_s']:.2f} s) "
          f"amortised over 450 evaluations)   max relative difference {o['max_rel_diff']:.1e}")
    print(f"  greedy search {o['greedy_s']:.2f} s   full replan (greedy + CMA-ES 45 it.) {o['replan_s']:.2f} s")
    print("  one 120 s trial: " + "   ".join(f"{name} {seconds:.1f} s" for name, seconds in o["trial_s"].items()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipp.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/bench"), help="folder for bench.json")
    parser.add_argument("--facets", type=int, default=2190, help="tank facet count")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per timed step (median)")
    args = parser.parse_args(argv)
    with threadpool_limits(limits=1):  # as in the sweep's workers; oversubscribed BLAS threads spin
        results = _run(args)
    report(results)
    args.out.mkdir(parents=True, exist_ok=True)
    temporary = args.out / "bench.json.tmp"
    temporary.write_text(json.dumps(results, indent=2))
    temporary.replace(args.out / "bench.json")
    print(f"wrote {args.out / 'bench.json'}")
    return 0


def _run(args) -> dict:
    return {
        "machine": {"python": platform.python_version(), "processor": platform.machine(),
                    "numpy": np.__version__},
        "foundation": foundation(args.facets, args.repeats),
        "sensing": sensing(args.repeats),
        "objective": planning(args.facets, args.repeats),
    }


if __name__ == "__main__":
    sys.exit(main())
