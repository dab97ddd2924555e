"""The global planner (ipp.planners.tour, issue 28 item 1) on the coarse tank of tests/conftest.py.

The references here are independent of the planner's fast gain: the chained greedy is recomputed with the full
covariance update of Eq. 4 (every reading its own row, repeats not merged, no trace trick) on a dense copy."""

from itertools import pairwise

import numpy as np
import pytest

from ipp import ties
from ipp.fields import heat
from ipp.map import GaussianMap
from ipp.mission import run_mission
from ipp.planners.tour import GlobalPlanner
from ipp.priors import mgp

pytestmark = pytest.mark.usefixtures("one_blas_thread")
BUDGET = 60.0


@pytest.fixture(scope="module")
def prior(tank_world):
    return mgp(tank_world.scene)


@pytest.fixture(scope="module")
def gmap(tank_world, prior):
    return GaussianMap.from_prior(prior, tank_world.scene.mapped)


def fused_trace(world, cov: np.ndarray, sequence) -> float:
    """Tr(P⁺) over the mapped facets after fusing the library views of ``sequence`` into ``cov`` (F, F): the batch
    Kalman update P − P Hᵀ (H P Hᵀ + R)⁻¹ H P with one row of H per reading (Eq. 4)."""
    views = world.library.views
    noise = world.camera.noise_var(views.distances)
    spans = [np.arange(views.indptr[c], views.indptr[c + 1]) for c in sequence]
    rows = np.concatenate(spans) if spans else np.empty(0, np.int64)
    facets, r = views.facets[rows], noise[rows]
    cross = cov[:, facets]  # P Hᵀ (F, m)
    post = cov - cross @ np.linalg.solve(cov[np.ix_(facets, facets)] + np.diag(r), cross.T)
    return float(np.trace(post[np.ix_(world.scene.mapped, world.scene.mapped)]))


def naive_gain(world, gmap, sequence) -> float:
    prior_trace = float(np.trace(gmap.cov[np.ix_(world.scene.mapped, world.scene.mapped)]))
    return prior_trace - fused_trace(world, gmap.cov, sequence)


def naive_chained_greedy(world, gmap, start, remaining, max_range):
    """Alg. 1's step (marginal gain / max(segment time, 1/f), line of sight within max_range) repeated while the
    next viewpoint arrives within ``remaining`` s; gains by :func:`naive_gain`, ties to the lowest index."""
    poses, sequence, pose, arrival = world.library.poses, [], np.asarray(start, float), 0.0
    while True:
        hop = np.maximum(world.travel_time(pose, poses), world.camera.period)
        eligible = np.flatnonzero(world.reachable(pose, max_range) & (arrival + hop <= remaining + 1e-9))
        if len(eligible) == 0:
            return sequence
        base = naive_gain(world, gmap, sequence)
        scores = [(naive_gain(world, gmap, sequence + [int(c)]) - base) / hop[c] for c in eligible]
        best = int(eligible[ties.argbest(scores)])
        sequence.append(best)
        arrival += hop[best]
        pose = poses[best]


def feasible(world, start, sequence, remaining, max_range) -> bool:
    pose, arrival = np.asarray(start, float), 0.0
    for c in sequence:
        if not world.reachable(pose, max_range)[c]:
            return False
        arrival += max(world.travel_time(pose, world.library.poses[[c]])[0], world.camera.period)
        pose = world.library.poses[c]
    return arrival <= remaining + 1e-9


def test_offline_objective_at_least_the_chained_greedy(tank_world, gmap):
    start = tank_world.scene.start
    planner = GlobalPlanner(anneal_steps=80, optimize=False)
    planner.plan(tank_world, gmap, start, 0.0, BUDGET, np.random.default_rng(3))
    report = planner.report
    greedy = naive_chained_greedy(tank_world, gmap, start, BUDGET, 16.0)
    greedy_gain = naive_gain(tank_world, gmap, greedy)
    assert len(greedy) >= 5  # a real chain: 60 s of hops of at least 1/f = 5 s
    assert report.greedy == greedy
    assert report.greedy_score == pytest.approx(greedy_gain, rel=1e-9)  # the fast gain (Eq. 5) vs Eq. 4
    assert feasible(tank_world, start, report.tour, BUDGET, 16.0)
    tour_gain = naive_gain(tank_world, gmap, report.tour)
    assert report.tour_score == pytest.approx(tour_gain, rel=1e-9)
    assert tour_gain >= greedy_gain * (1 - 1e-12)


def test_the_anneal_improves_on_the_greedy_somewhere(tank_world, gmap):
    """The search is not the greedy in disguise: over a few seeds and budgets it finds a strictly better tour."""
    start, gains = tank_world.scene.start, []
    for seed in range(3):
        planner = GlobalPlanner(anneal_steps=300, temperature=0.002, optimize=False)
        planner.plan(tank_world, gmap, start, 0.0, 120.0, np.random.default_rng(seed))
        gains.append(planner.report.tour_score / planner.report.greedy_score - 1)
    assert min(gains) >= -1e-12
    assert max(gains) > 1e-6, gains


def test_a_repaired_tour_is_a_counted_note(tank_world, gmap):
    """From the tank's start over 120 s the polynomial through the tour bulges into the tank: flown (optimize=False),
    its repair is one line of notes, and a plan without a repair has none."""
    planner = GlobalPlanner(optimize=False)
    flown = planner.plan(tank_world, gmap, tank_world.scene.start, 0.0, 120.0, np.random.default_rng(0))
    assert not tank_world.is_safe(tank_world.trajectory(planner.report.route))
    assert len(planner.notes) == 1 and planner.notes[0].startswith("tour: trajectory repaired")
    assert tank_world.is_safe(flown)
    planner.plan(tank_world, gmap, tank_world.scene.start, 0.0, 10.0, np.random.default_rng(0))
    assert tank_world.is_safe(tank_world.trajectory(planner.report.route)) and planner.notes == []


class Counting(GlobalPlanner):
    """The global planner, counting its plan() calls and recording Tr(P) and the predicted gain at each."""

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        trajectory = super().plan(world, gmap, start, elapsed, remaining, rng)
        chosen = self.report.optimized if self.report.chosen == "cmaes" else self.report.tour_evaluation
        self.calls.append((elapsed, gmap.trace(), chosen.gain))
        return trajectory


def mission(world, prior, planner, field=0, budget=BUDGET):
    planner.calls = []
    result = run_mission(world, planner, prior, heat(world.scene, field), budget, np.random.default_rng(11),
                         np.random.default_rng(12))
    return result


def test_flies_the_whole_budget_from_one_plan_and_its_prediction_is_exact(tank_world, prior):
    """protocol=paper (fixed hyperparameters): Tr(P) at the end is the plan-time Tr(P) minus the plan's predicted
    gain, for any field (the covariance never sees the values)."""
    finals = []
    for field in (0, 3):
        planner = Counting(anneal_steps=30, iterations=3)
        result = mission(tank_world, prior, planner, field)
        assert len(planner.calls) == 1
        assert max(r["replan"] for r in result.records) == 1
        assert result.records[-1]["t"] == pytest.approx(BUDGET)  # images every 5 s up to the budget
        (_, trace, predicted), = planner.calls
        assert result.records[-1]["trace"] == pytest.approx(trace - predicted, rel=1e-9)
        finals.append(result.records[-1]["trace"])
        assert result.fallbacks == len(result.planner_notes)
    assert finals[0] == pytest.approx(finals[1], rel=1e-12)


def test_replan_every_replans_from_where_it_is(tank_world, prior):
    planner = Counting(anneal_steps=20, iterations=2, replan_every=20.0)
    result = mission(tank_world, prior, planner)
    elapsed = [call[0] for call in planner.calls]
    assert 2 <= len(elapsed) <= 3, elapsed  # each flown piece lasts >= 20 s of the 60 s budget
    assert elapsed[0] == 0.0 and all(b - a >= 20.0 - 1e-9 for a, b in pairwise(elapsed))
    assert max(r["replan"] for r in result.records) == len(elapsed)
    assert result.records[-1]["t"] <= BUDGET + 1e-9


def test_same_generator_seed_same_plan(tank_world, gmap):
    def waypoints(seed):
        planner = GlobalPlanner(anneal_steps=40, iterations=3)
        trajectory = planner.plan(tank_world, gmap, tank_world.scene.start, 0.0, BUDGET, np.random.default_rng(seed))
        return trajectory.waypoints, planner.report.tour

    (a, tour_a), (b, tour_b) = waypoints(7), waypoints(7)
    np.testing.assert_array_equal(a, b)
    assert tour_a == tour_b


@pytest.mark.parametrize("setting, value", [
    ("max_range", 0.0), ("sigma", -1.0), ("anneal_steps", -1), ("anneal_steps", 2.5), ("iterations", -3),
    ("temperature", float("nan")), ("temperature", -0.1), ("replan_every", 0.0), ("replan_every", float("inf")),
    ("replan_every", True),
])
def test_bad_settings_are_one_line_errors(setting, value):
    with pytest.raises(ValueError, match=rf"^global planner: {setting}=") as error:
        GlobalPlanner(**{setting: value})
    assert "\n" not in str(error.value) and "expected" in str(error.value)


def test_bad_population_is_ipps_one_line_error():
    with pytest.raises(ValueError, match=r"population=1, expected null or at least 2$"):
        GlobalPlanner(population=1)


def test_planner_global_composes_and_its_settings_are_typed():
    """``planner=global`` composes to this planner with the yaml's settings; ``global`` is a Python keyword, so its
    settings are ``planner.KEY`` (no ``planners.global`` entry, :func:`ipp.registry.registry_schema`)."""
    from hydra import compose, initialize_config_module
    from hydra.utils import instantiate

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose("config", ["planner=global", "planner.replan_every=30", "planner.anneal_steps=7"])
    planner = instantiate(cfg.planner)
    assert isinstance(planner, GlobalPlanner)
    assert (planner.replan_every, planner.anneal_steps, planner.iterations) == (30.0, 7, 20)


def test_offline_benchmark_rows(small_tank, capsys, tmp_path):
    """``python -m ipp.bench --offline``'s measurement on the coarse tank: one row per seed, medians of the rows,
    and the predicted gain of the plan flown never above the Tr(P) it reduces."""
    from ipp.bench.offline import offline, report_offline

    results = offline(facets=400, seeds=2, settings={"anneal_steps": 10, "iterations": 2})
    rows = results["rows"]
    assert [row["seed"] for row in rows] == [0, 1] and results["facets"] == small_tank.n_facets
    assert results["median"]["plan_s"] == pytest.approx(np.median([row["plan_s"] for row in rows]))
    for row in rows:
        assert row["tour_score"] >= row["greedy_score"] * (1 - 1e-12)
        assert 0 < row["predicted_gain"] < row["trace_before"]
        assert row["chosen"] in ("tour", "cmaes") and row["duration_s"] >= results["budget_s"] - 1e-9
        assert row["plan_s"] >= row["search_s"] + row["cmaes_s"] - 1e-6
    import time

    from analysis import docs_bench  # its ipp docs-results page shows the very table the run printed
    from ipp.bench import write_json
    from ipp.bench.cli import run_record, shown

    printed = shown(report_offline, results)
    assert "median plan" in printed and capsys.readouterr().out.rstrip("\n") == printed
    write_json(tmp_path / "offline.json", {**results, "printed": {"offline": printed},
                                           "run": run_record(["--offline"], time.perf_counter(),
                                                             "2026-01-01T00:00:00+00:00", None)})
    page = docs_bench.bench_page(docs_bench.read_bench(tmp_path, "bench"), "% generated")
    assert f"```text\n{printed.rstrip()}\n```" in page and "`python -m ipp.bench --offline`" in page
