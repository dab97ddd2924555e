"""``python -m ipp.bench --offline``: the global planner's whole-mission plan on the paper's tank (issue 28 item 1).

One plan before take-off (t = 0, the whole budget remaining, the map after the start image as the mission hands it
over) per seed of the planner's Generator, on one BLAS thread: its wall time split into the discrete search (chained
greedy + simulated annealing, and the tour's extension and flight check) and CMA-ES, the gain evaluations, the
chained greedy's and the tour's scores, the flown plan's predicted gain and which plan it was. Target: median plan
<= 60 s on the 2224-facet tank."""

from __future__ import annotations

import numpy as np

from ipp.bench import once


def offline(facets: int = 2190, budget: float = 120.0, seeds: int = 3, settings: dict | None = None) -> dict:
    """Rows of :func:`offline_row` for seeds 0 .. ``seeds`` − 1 and their medians, on ``cylinder_tank(facets)``."""
    from ipp.fields import heat
    from ipp.map import from_prior
    from ipp.planners import World
    from ipp.priors import mgp
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=facets)
    world, prior = World.build(scene), mgp(scene)
    gmap = from_prior(prior, scene.mapped)
    shot = world.imaging.oriented(np.asarray(scene.start, float), world.yaws)[0]
    reading = world.camera.measure(scene, heat(scene, 0), shot, np.random.default_rng(0))
    gmap.fuse(reading.facets, reading.values, reading.variances)  # the start image, fused before the first plan
    rows = [offline_row(world, gmap, scene.start, budget, seed, settings or {}) for seed in range(seeds)]
    medians = {key: float(np.median([row[key] for row in rows])) for key in ("plan_s", "search_s", "cmaes_s")}
    return {"facets": scene.n_facets, "library": len(world.library), "budget_s": budget, "settings": settings or {},
            "rows": rows, "median": medians}


def offline_row(world, gmap, start, budget: float, seed: int, settings: dict) -> dict:
    """One timed plan of a :class:`ipp.planners.tour.GlobalPlanner` with ``settings`` from ``start`` (4,)."""
    from ipp.planners.tour import GlobalPlanner

    planner = GlobalPlanner(**settings)
    plan_s, trajectory = once(lambda: planner.plan(world, gmap, start, 0.0, budget, np.random.default_rng(seed)))
    r = planner.report
    flown = r.optimized if r.chosen == "cmaes" else r.tour_evaluation
    return {"seed": seed, "plan_s": plan_s, "search_s": r.search_s, "cmaes_s": r.cmaes_s,
            "evaluations": r.evaluations, "greedy_viewpoints": len(r.greedy), "greedy_score": r.greedy_score,
            "tour_viewpoints": len(r.tour), "tour_score": r.tour_score, "waypoints": len(trajectory.waypoints),
            "duration_s": trajectory.duration, "chosen": r.chosen, "predicted_gain": flown.gain,
            "trace_before": gmap.trace(), "notes": list(planner.notes)}


def report_offline(results: dict) -> None:
    print(f"global planner, one whole-mission plan on the tank ({results['facets']} facets, {results['library']} "
          f"library viewpoints, budget {results['budget_s']:g} s, one BLAS thread):")
    print(f"{'seed':>5}{'plan':>9}{'search':>9}{'CMA-ES':>9}{'evals':>7}{'greedy':>10}{'tour':>10}{'flown':>7}"
          f"{'predicted':>11}")
    for r in results["rows"]:
        print(f"{r['seed']:>5}{r['plan_s']:>8.1f}s{r['search_s']:>8.1f}s{r['cmaes_s']:>8.1f}s{r['evaluations']:>7d}"
              f"{r['greedy_score']:>10.1f}{r['tour_score']:>10.1f}{r['chosen']:>7}{r['predicted_gain']:>11.1f}")
    m = results["median"]
    print(f"  median plan {m['plan_s']:.1f} s (search {m['search_s']:.1f} s, CMA-ES {m['cmaes_s']:.1f} s); "
          "target <= 60 s")
