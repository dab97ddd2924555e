"""Decisions that a last-bit float difference must not flip (issue 24, item 1): the tie and threshold rules of
ipp.ties, each against a naive reference, and the decisions that use them on inputs a few ulps apart."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipp import golden, ties
from ipp.map import GaussianMap
from ipp.planners import InformativePlanner, RandomPlanner, World
from ipp.planners.base import Objective
from ipp.planners.coverage import max_coverage, tour_order
from ipp.priors import mgp
from ipp.sensors import Camera, Views


def _naive_argbest(scores, rtol):
    """Reference: scan in index order, keep the first whose score is within rtol·|max| of the max."""
    best = max(s for s in scores if not math.isnan(s))
    for index, score in enumerate(scores):
        if score >= best - rtol * max(abs(best), ties.SCORE_FLOOR):
            return index
    raise AssertionError("unreachable")


@pytest.mark.parametrize("seed", range(20))
def test_argbest_is_the_first_score_within_tolerance_of_the_max(seed):
    rng = np.random.default_rng(seed)
    scores = rng.uniform(-1, 1, 12) * 10 ** rng.uniform(-3, 3)
    tied = rng.choice(12, 3, replace=False)
    scores[tied] = np.abs(scores).max() * 2 * (1 + rng.uniform(-1, 1, 3) * 1e-13)  # three ties a few ulps apart
    assert ties.argbest(scores) == _naive_argbest(scores.tolist(), ties.SCORE_RTOL) == int(np.sort(tied)[0])
    assert ties.argleast(-scores) == ties.argbest(scores)


def test_argbest_edge_cases():
    assert ties.argbest([1.0, 1.0 + 1e-12, 0.5]) == 0  # within 1e-9 relative: the lowest index
    assert ties.argbest([1.0, 1.0 + 1e-6, 0.5]) == 1  # a real difference wins
    assert ties.argbest([np.nan, 2.0, 2.0]) == 1  # NaN never wins
    assert ties.argbest([0.0, 0.0]) == 0
    assert ties.argbest([-np.inf, -np.inf, 1.0]) == 2
    with pytest.raises(ValueError, match="argbest: scores of shape"):
        ties.argbest([])
    with pytest.raises(ValueError, match="argbest: scores of shape"):
        ties.argbest([np.nan])


def test_beats_needs_a_real_margin():
    """CMA-ES's best-so-far and its plan against the greedy one change only by more than SCORE_RTOL relative."""
    assert not ties.beats(1.0 + 1e-12, 1.0) and not ties.beats(1.0, 1.0) and ties.beats(1.0 + 1e-6, 1.0)
    assert ties.beats(-1.0, -1.0 - 1e-6) and not ties.beats(-1.0, -1.0 - 1e-13)
    assert ties.beats(0.0, -math.inf) and not ties.beats(math.nan, 0.0)


def test_thresholds_are_inclusive_up_to_the_tolerance():
    np.testing.assert_array_equal(ties.at_least([0.6 - 1e-12, 0.6 - 1e-6, 0.6], 0.6), [True, False, True])
    np.testing.assert_array_equal(ties.at_most([16 + 1e-12, 16 + 1e-6, 16.0], 16.0), [True, False, True])
    key = ties.sort_key([1.0 + 4e-16, 1.0, 1.0 - 2e-16, 0.5])
    np.testing.assert_array_equal(np.argsort(key, kind="stable"), [3, 0, 1, 2])  # ulps apart: index order


def test_max_coverage_ties_congruent_areas_whose_float_sums_differ():
    """Pose 0 and pose 1 see three facets of areas {0.1, 0.2, 0.3} each: mathematically the same area, but
    summed in facet order 0.3+0.2+0.1 = 0.6 and 0.1+0.2+0.3 = 0.6000000000000001. The tie goes to pose 0
    (the old np.argmax took pose 1 by round-off)."""
    areas = np.array([0.3, 0.2, 0.1, 0.1, 0.2, 0.3])
    assert areas[:3].sum() != areas[3:].sum()  # the premise: the float sums differ
    views = Views(indptr=np.array([0, 3, 6]), facets=np.arange(6), distances=np.full(6, 4.0), n_facets=6)
    assert max_coverage(views, np.ones(6, bool), areas, 1).tolist() == [0]


def test_tour_nearest_neighbour_ties_go_to_the_lowest_node():
    """Nodes 1 and 2 both 5 m from the start up to round-off (node 2 one ulp nearer): the tour visits 1 first."""
    five = 5.0
    nearer = np.nextafter(five, 0.0)
    distances = np.array([[0.0, five, nearer], [five, 0.0, 8.0], [nearer, 8.0, 0.0]])
    assert tour_order(distances).tolist() == [1, 2]


def test_camera_boundaries_are_inclusive_up_to_round_off():
    """A facet straight ahead on the optical axis at max_range·(1 + 2e-16) (one ulp past 8 m) and facing the
    camera is seen; the old exact test dropped it."""
    camera = Camera()
    pitch = math.radians(camera.pitch_deg)
    d = np.nextafter(camera.max_range, math.inf)
    v = np.array([[d * math.cos(pitch), 0.0, -d * math.sin(pitch)]])
    ok, distance = camera._frame_tests(v, 1.0, 0.0, np.array([d]))
    assert distance[0] > camera.max_range and ok[0]
    far = v * (1 + 1e-6)  # a real difference stays out
    assert not camera._frame_tests(far, 1.0, 0.0, np.array([d * (1 + 1e-6)]))[0][0]


# -- item 4: a route cut short is a counted note, not a silent break ----------------------------------------

@pytest.fixture(scope="module")
def world(small_tank):
    return World.build(small_tank)


def _strand_after_first_hop(monkeypatch, world):
    """World.reachable as usual from the start, nothing from any later waypoint."""
    original, calls = World.reachable, []

    def reachable(self, start, max_range):
        calls.append(start)
        found = original(self, start, max_range)
        return found if len(calls) == 1 else np.zeros_like(found)

    monkeypatch.setattr(World, "reachable", reachable)


@pytest.mark.parametrize("make", [lambda: InformativePlanner(optimize=False), lambda: RandomPlanner()])
def test_a_route_cut_short_is_flown_with_a_counted_note(world, small_tank, monkeypatch, make):
    planner = make()
    gmap = GaussianMap.from_prior(mgp(small_tank), small_tank.mapped)
    _strand_after_first_hop(monkeypatch, world)
    trajectory = planner.plan(world, gmap, small_tank.start, 0.0, 120.0, np.random.default_rng(0))
    assert len(trajectory.waypoints) >= 2
    cut = [note for note in planner.notes if "route cut to 2 of 4 waypoints" in note]
    assert len(cut) == 1, planner.notes
    assert "max_range 16 m" in cut[0]


def test_objective_counts_a_sample_at_the_radius_up_to_round_off_as_clear(world, small_tank):
    """The objective's collision count uses the same inclusive threshold as the flight check."""
    gmap = GaussianMap.from_prior(mgp(small_tank), small_tank.mapped)
    objective = Objective(world, gmap, 0.0, 120.0, 100.0)
    trajectory = world.trajectory(np.array([small_tank.start, small_tank.start + [0, 0, 2.0, 0]]))
    assert objective(trajectory).collisions == 0


# -- the dispatch switch the golden test relies on ------------------------------------------------------------

def test_npy_disable_cpu_features_changes_what_numpy_dispatches_in_a_subprocess():
    own = golden.dispatch(golden.own_env())
    try:
        env = golden.baseline_env()
    except RuntimeError as error:  # a CPU without AVX2 / AVX-512: nothing to switch off
        pytest.skip(str(error))
    base = golden.dispatch(env)
    off = env["NPY_DISABLE_CPU_FEATURES"].split()
    assert off and all(feature in own["found"] for feature in off)
    assert not set(off) & set(base["found"]), (off, base)
    assert base["baseline"] == own["baseline"]
