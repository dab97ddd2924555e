"""Quick mode of ``python -m ipp.bench``: foundation (geodesics, prior, fusion), sensing (ESDF, library,
visibility), and planning (the fast gain vs the sequential references, greedy, ipp's and MCTS's replans, one trial
per planner) on the paper's tank, side by side."""

from __future__ import annotations

import tempfile
from functools import partial

import numpy as np

from ipp.bench import interleaved_times, max_relative_difference, median_time, once
from ipp.bench.workload import candidate_trajectories, eq4_gain, fused_gain, visibility


def foundation(facets: int, repeats: int) -> dict:
    """Tank geodesics + mGP prior cold and from cache; one 300-facet fusion into the tank map."""
    from ipp.geodesic import facet_distances
    from ipp.map import GaussianMap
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
    """Visibility of 1 and 1000 poses (occlusion on / off), ESDF build and library build, cold and cached;
    best yaw of 10 positions, line of sight to 50 ends, and one 4-waypoint trajectory build."""
    from ipp.geometry import ESDF, UAV_RADIUS, line_of_sight_many
    from ipp.scenes import airliner, cylinder_tank
    from ipp.sensors import Camera
    from ipp.trajectory import Trajectory
    from ipp.viewpoints import best_yaw, build_library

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
            camera, start = Camera(), library.positions[0]
            best_yaw(scene, camera, library.positions[:10])  # warm the facet-centre KD-tree
            row["best_yaw_10_s"] = median_time(partial(best_yaw, scene, camera, library.positions[:10]), repeats)
            ends = np.random.default_rng(3).uniform(scene.box[0], scene.box[1], size=(50, 3))
            row["line_of_sight_50_s"] = median_time(partial(line_of_sight_many, esdf, start, ends,
                                                            radius=UAV_RADIUS), 5 * repeats)
        poses = _random_poses(scene, np.random.default_rng(0), 1000)
        scene.mesh.ray.intersects_any(np.zeros((1, 3)), np.ones((1, 3)))  # build the ray engine once
        for occlusion in (True, False):
            camera = Camera(occlusion=occlusion)
            tag = "occluded" if occlusion else "unoccluded"
            row[f"visible_1_{tag}_s"] = median_time(partial(camera.visible, scene, poses[0]), 20 * repeats)
            row[f"visible_1000_{tag}_s"] = median_time(partial(camera.views, scene, poses), repeats)
        rows[scene.name] = row
    waypoints = np.array([[-7.07, -7.07, 4, np.pi / 4], [0, -10, 8, 1.0], [8, -3, 12, 2.5], [10, 5, 6, -2.5]])
    rows["cylinder"]["trajectory_build_s"] = median_time(partial(Trajectory.through, waypoints), 100 * repeats)
    return rows


def replans(world, gmap, start: np.ndarray, rounds: int) -> dict:
    """Wall times of ipp's full replan (greedy + CMA-ES, its defaults) and of MCTS's (``planner=mcts``'s defaults)
    from ``start`` (4,) on ``gmap`` with 120 s left, interleaved over ``rounds`` rounds (a slow spell of a shared
    machine hits both), round k's planner stream ``default_rng(k)``: the medians and every round's times."""
    from ipp.planners import InformativePlanner
    from ipp.planners.mcts import MCTSPlanner

    planners = {"ipp": InformativePlanner(), "mcts": MCTSPlanner()}
    seeds = {name: iter(range(rounds)) for name in planners}

    def replan(name):
        planners[name].plan(world, gmap, start, 0.0, 120.0, np.random.default_rng(next(seeds[name])))

    times = interleaved_times({name: partial(replan, name) for name in planners}, rounds)
    mcts = planners["mcts"]
    return {"replan_s": float(np.median(times["ipp"])), "mcts_replan_s": float(np.median(times["mcts"])),
            "mcts_settings": {"horizon": mcts.horizon, "rollouts": mcts.rollouts, "waypoints": mcts.waypoints},
            "replan_round_s": {name: [float(x) for x in value] for name, value in times.items()}}


def planning(facets: int, repeats: int, trajectories: int = 50) -> dict:
    """Objective: the fast gain vs the sequential references on the same CMA-ES candidate trajectories
    (visibility computed once for both); greedy, replan and one trial per planner."""
    from ipp.fields import heat
    from ipp.map import GaussianMap
    from ipp.mission import run_mission
    from ipp.planners import PLANNERS, InformativePlanner, Objective, World
    from ipp.priors import mgp
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=facets)
    world, prior = World.build(scene), mgp(scene)
    gmap = GaussianMap.from_prior(prior, scene.mapped)
    setup_s, objective = once(lambda: Objective(world, gmap, 0.0, 120.0, 100.0))  # forms P W P
    paths = candidate_trajectories(world, gmap, scene.start, trajectories)
    views, noise = visibility(world, objective, paths)

    def fast():
        return [objective.gain(v.facets, r) for v, r in zip(views, noise, strict=True)]

    def reference(gain):
        return [gain(gmap, v, r) for v, r in zip(views, noise, strict=True)]

    gains, eq4, fused = fast(), reference(eq4_gain), reference(fused_gain)
    times = interleaved_times({"fast": fast, "eq4": partial(reference, eq4_gain),
                               "fuse": partial(reference, fused_gain)}, repeats)
    with_views_s = median_time(lambda: [objective.information(objective.images(path)) for path in paths],
                               repeats) / len(paths)
    max_rel = max(max_relative_difference(gains, eq4), max_relative_difference(gains, fused))
    planner = InformativePlanner()
    greedy_s = median_time(lambda: planner.greedy(world, objective, scene.start), repeats)
    replan = replans(world, gmap, scene.start, max(1, repeats // 2))
    truth = heat(scene, 0)
    trial_s = {name: once(lambda make=make: run_mission(world, make(), prior, truth, 120.0, np.random.default_rng(1),
                                                       np.random.default_rng(2)))[0]
               for name, make in PLANNERS.items()}
    fast_s, eq4_s, fuse_s = (float(np.median(times[name])) / len(paths) for name in ("fast", "eq4", "fuse"))
    return {"facets": scene.n_facets, "trajectories": len(paths),
            "images_per_trajectory": float(np.mean([len(v.indptr) - 1 for v in views])),
            "facets_per_trajectory": float(np.median([len(np.unique(v.facets)) for v in views])),
            "setup_s": setup_s, "fast_s": fast_s, "reference_s": eq4_s, "fuse_reference_s": fuse_s,
            "speedup": float(np.median(times["eq4"] / times["fast"])),
            "speedup_vs_fuse": float(np.median(times["fuse"] / times["fast"])),
            "speedup_with_setup": eq4_s / (fast_s + setup_s / 450), "with_views_s": with_views_s,
            "max_rel_diff": max_rel, "greedy_s": greedy_s, **replan, "trial_s": trial_s,
            "round_s": {name: [float(x) for x in times[name]] for name in ("fast", "eq4", "fuse")}}  # all candidates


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
        print(f"  {name}: occlusion costs {occlusion:.2f}x for 1000 poses; 1000 poses batched cost {batch:.0f}x one;"
              f" best yaw of 10 positions x 36 yaws {r['best_yaw_10_s'] * 1e3:.1f} ms; line of sight to 50 ends"
              f" {r['line_of_sight_50_s'] * 1e3:.2f} ms")
    if "trajectory_build_s" in results["sensing"].get("cylinder", {}):
        print(f"  trajectory through 4 waypoints (min snap, limits enforced): "
              f"{results['sensing']['cylinder']['trajectory_build_s'] * 1e6:.0f} µs (median)")
    o = results["objective"]
    print(f"objective on the tank ({o['facets']} facets; {o['trajectories']} of the trajectories CMA-ES scores in a "
          f"replan, {o['images_per_trajectory']:.1f} images, {o['facets_per_trajectory']:.0f} facets each; "
          "visibility computed once for all):")
    print(f"  fast gain {o['fast_s'] * 1e3:.2f} ms   Eq. 4 per image (dense, on a copy) {o['reference_s'] * 1e3:.1f} ms"
          f"   speedup {o['speedup']:.0f}x   |   this package's syrk update per image {o['fuse_reference_s'] * 1e3:.1f}"
          f" ms   speedup {o['speedup_vs_fuse']:.0f}x   |   max relative difference {o['max_rel_diff']:.1e}")
    print(f"  with P W P ({o['setup_s']:.2f} s) amortised over 450 evaluations: {o['speedup_with_setup']:.0f}x;"
          f" fast gain including its visibility query {o['with_views_s'] * 1e3:.2f} ms")
    print(f"  greedy search {o['greedy_s']:.2f} s   full replan (greedy + CMA-ES 45 it.) {o['replan_s']:.2f} s")
    if "mcts_replan_s" in o:
        m = o["mcts_settings"]
        print(f"  MCTS replan (horizon {m['horizon']}, {m['rollouts']} rollouts) {o['mcts_replan_s']:.2f} s (median, "
              "interleaved with ipp's replan)")
    print("  one 120 s trial: " + "   ".join(f"{name} {seconds:.1f} s" for name, seconds in o["trial_s"].items()))
