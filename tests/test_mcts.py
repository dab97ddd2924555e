"""The MCTS planner (issue 28 item 2, ipp.planners.mcts): beats one-step greedy on a constructed case, checked
against a brute-force search over every branch of the horizon; seeded; never changes the map; one-line errors;
a real short mission on the coarse tank."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ipp.fields import heat
from ipp.map import GaussianMap
from ipp.mission import run_mission
from ipp.planners import InformativePlanner, Objective
from ipp.planners.mcts import MCTSPlanner
from ipp.priors import mgp
from ipp.sensors import Views
from ipp.viewpoints import Library

pytestmark = pytest.mark.usefixtures("one_blas_thread")  # as in a sweep's jobs (threaded LAPACK only syncs here)

RING, HEIGHT, RANGE = 10.0, 8.0, 5.0  # m: the constructed library's ring around the tank's axis, its range
ANGLES = {"A": 20.0, "E": 40.0, "C": -20.0, "D": -45.0, "F": -70.0}  # degrees; the start S at 0
SEEN = {"A": range(0, 60), "E": range(10, 40), "C": range(60, 80), "D": range(80, 160), "F": range(160, 190)}
"""Facets each pose sees: A the most, but from A only E is in range and it sees a part of A's facets again;
C sees little, yet leads to D (out of the start's range), which sees the most."""
VARIANCE, DISTANCE = 1.0, 5.0  # the hand-made map's prior variance per facet; every view's distance (m)


def ring_pose(degrees: float) -> np.ndarray:
    angle = np.radians(degrees)
    return np.array([RING * np.cos(angle), RING * np.sin(angle), HEIGHT, angle + np.pi])  # facing the axis


@pytest.fixture(scope="module")
def case(tank_world):
    """The coarse tank's world with a hand-made 5-pose library (ring poses, views chosen above), a map with
    independent facets (diagonal covariance: Eq. 5's gain in closed form), and the start pose S."""
    names = list(ANGLES)
    facets = [np.arange(SEEN[n].start, SEEN[n].stop, dtype=np.int64) for n in names]
    F = tank_world.scene.n_facets
    views = Views(np.concatenate([[0], np.cumsum([len(f) for f in facets])]).astype(np.int64),
                  np.concatenate(facets), np.full(sum(len(f) for f in facets), DISTANCE), F)
    poses = np.array([ring_pose(ANGLES[n]) for n in names])
    library = Library(poses, views, np.array([len(f) for f in facets]), np.arange(len(names)))
    world = dataclasses.replace(tank_world, library=library)
    gmap = GaussianMap(np.zeros(F), VARIANCE * np.eye(F))
    return world, gmap, ring_pose(0.0), names


def closed_form_reward(world, start, branch, remaining=1e9):
    """Independent reference of a branch's reward: facets independent with variance p, so each facet read with
    noises r_k ends at 1 / (1/p + Σ 1/r_k) and the gain is Σ (p − that); time = Σ max(travel, 1/f)."""
    poses = np.vstack([start, world.library.poses[list(branch)]])
    times = [max(world.travel_time(poses[k], poses[k + 1:k + 2])[0], world.camera.period) for k in range(len(branch))]
    precision = {}
    for c in branch:
        seen, distances = world.library.views[c]
        for facet, noise in zip(seen, world.camera.noise_var(distances), strict=True):
            precision[facet] = precision.get(facet, 1 / VARIANCE) + 1 / noise
    return sum(VARIANCE - 1 / q for q in precision.values()) / sum(times)


def brute_force(world, start, horizon):
    """Every branch of ``horizon`` library poses, each reachable from the one before: the best and its reward."""
    branches = [()]
    for _ in range(horizon):
        branches = [b + (int(c),) for b in branches
                    for c in np.flatnonzero(world.reachable(world.library.poses[b[-1]] if b else start, RANGE))]
    rewards = [closed_form_reward(world, start, b) for b in branches]
    return branches[int(np.argmax(rewards))], max(rewards), branches


def test_the_constructed_graph_is_the_designed_one(case):
    world, _, start, names = case
    reach = {n: {names[c] for c in np.flatnonzero(world.reachable(world.library.poses[i], RANGE))}
             for i, n in enumerate(names)}
    assert {names[c] for c in np.flatnonzero(world.reachable(start, RANGE))} == {"A", "C"}
    assert reach == {"A": {"E"}, "E": {"A"}, "C": {"D"}, "D": {"C", "F"}, "F": {"D"}}


def test_mcts_beats_one_step_greedy_and_finds_the_brute_force_optimum(case):
    world, gmap, start, names = case
    greedy = InformativePlanner(optimize=False, waypoints=4, max_range=RANGE)
    route = greedy.greedy(world, Objective(world, gmap, 0.0, 1e9, 100.0), start)
    greedy_branch = tuple(int(np.flatnonzero(np.all(world.library.poses == p, axis=1))[0]) for p in route[1:])
    assert [names[c] for c in greedy_branch] == ["A", "E", "A"]  # the best first step, then nothing new
    best_branch, best, branches = brute_force(world, start, 3)
    assert len(branches) == 3 and [names[c] for c in best_branch] == ["C", "D", "F"]  # a worse first step
    planner = MCTSPlanner(waypoints=4, horizon=3, rollouts=40, max_range=RANGE)
    found, reward = planner.search(world, gmap, start, 1e9, np.random.default_rng(0))
    assert found == best_branch
    np.testing.assert_allclose(reward, best, rtol=1e-12)  # the fast gain (Cholesky) vs the closed form
    greedy_reward = closed_form_reward(world, start, greedy_branch)
    np.testing.assert_allclose(planner.reward(world, gmap.information_gain(), start, greedy_branch, 1e9),
                               greedy_reward, rtol=1e-12)
    assert reward > 1.8 * greedy_reward  # C, D, F see 130 new facets; A, E, A 60 (E re-reads 30 of them)
    trajectory = planner.plan(world, gmap, start, 0.0, 1e9, np.random.default_rng(0))
    np.testing.assert_allclose(trajectory.waypoints, np.vstack([start, world.library.poses[list(best_branch)]]))


def test_images_past_the_remaining_budget_earn_nothing(case):
    world, gmap, start, names = case
    planner = MCTSPlanner(waypoints=2, horizon=3, max_range=RANGE)
    branch = tuple(names.index(n) for n in ("C", "D", "F"))
    period = world.camera.period  # every hop here is shorter than one camera period: TIME = 1/f each
    np.testing.assert_allclose(planner.reward(world, gmap.information_gain(), start, branch, 2 * period),
                               closed_form_reward(world, start, branch[:2]) * 2 / 3, rtol=1e-12)
    assert planner.reward(world, gmap.information_gain(), start, branch, 0.5 * period) == 0.0


def test_short_branches_are_flown_shorter_and_counted(case):
    world, gmap, start, names = case
    cut = dataclasses.replace(world, library=dataclasses.replace(world.library, poses=world.library.poses.copy()))
    cut.library.poses[names.index("D")] = ring_pose(-90.0)  # D out of C's range: C is a dead end
    cut.library.poses[names.index("E")] = ring_pose(90.0)  # and A too
    planner = MCTSPlanner(waypoints=4, horizon=3, rollouts=10, max_range=RANGE)
    trajectory = planner.plan(cut, gmap, start, 0.0, 1e9, np.random.default_rng(0))
    assert len(trajectory.waypoints) == 2 and len(planner.notes) == 1 and "route cut to 2 of 4" in planner.notes[0]


@pytest.fixture(scope="module")
def tank_map(tank_world):
    return GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)


def test_reward_is_the_trace_drop_of_fusing_the_branch_on_a_copy(tank_world, tank_map):
    """On the real correlated map: reward × Σ TIME = Tr_m(P) − Tr_m(P after fusing the branch's library views on a
    copy) (Eq. 4 applied, vs the fast Eq. 5 form), for branches from the start."""
    planner, start = MCTSPlanner(), tank_world.scene.start
    views, rng = tank_world.library.views, np.random.default_rng(3)
    for _ in range(4):
        branch = tuple(int(c) for c in rng.choice(len(tank_world.library), 4))
        copy = tank_map.copy()
        for c in branch:
            seen, distances = views[c]
            copy.fuse_covariance(seen, tank_world.camera.noise_var(distances))
        total = planner.branch_times(tank_world, start, branch).sum()
        np.testing.assert_allclose(planner.reward(tank_world, tank_map.information_gain(), start, branch, 1e9) * total,
                                   tank_map.trace() - copy.trace(), rtol=1e-9)


def test_uct_finds_the_brute_force_optimum_on_the_coarse_tank_scoring_part_of_the_branches(tank_world, tank_map):
    """The real coarse-tank library graph at max_range 9 m: 613 branches of 3 from library pose 0. 400 rollouts find
    the best (measured: 100 and 200 rollouts do not) while scoring only part of them."""
    start, planner = tank_world.library.poses[0], MCTSPlanner(horizon=3, rollouts=400, max_range=9.0)
    gain = tank_map.information_gain()
    branches = [()]
    for _ in range(3):
        branches = [b + (int(c),) for b in branches
                    for c in np.flatnonzero(tank_world.reachable(tank_world.library.poses[b[-1]] if b else start, 9.0))]
    rewards = [planner.reward(tank_world, gain, start, b, 1e9) for b in branches]  # the reward: checked above
    found, reward = planner.search(tank_world, tank_map, start, 1e9, np.random.default_rng(0))
    assert len(branches) == 613 and planner.report["branches_scored"] < len(branches)
    assert found == branches[int(np.argmax(rewards))] and reward == max(rewards)


def test_seeded_and_the_map_is_not_changed(tank_world, tank_map):
    start = tank_world.scene.start
    before, cov = tank_map.fingerprint(), tank_map.cov.copy()
    planner = MCTSPlanner(rollouts=80)
    plans = [planner.plan(tank_world, tank_map, start, 0.0, 60.0, np.random.default_rng(seed)).waypoints
             for seed in (7, 7, 8)]
    np.testing.assert_array_equal(plans[0], plans[1])
    assert tank_map.fingerprint() == before and np.array_equal(tank_map.cov, cov)
    assert planner.report["rollouts"] == 80 and planner.report["branches_scored"] <= 80
    assert len(plans[0]) == 4 and np.allclose(plans[0][0], start)


@pytest.mark.parametrize(("settings", "message"), [
    ({"waypoints": 1}, "waypoints=1, expected an integer >= 2"),
    ({"horizon": 2}, "horizon=2, expected an integer >= 3"),
    ({"waypoints": 6, "horizon": 4}, "horizon=4, expected an integer >= 3 and >= waypoints - 1 = 5"),
    ({"rollouts": 0}, "rollouts=0, expected an integer >= 1"),
    ({"exploration": -1.0}, "exploration=-1.0, expected a finite number >= 0"),
    ({"exploration": float("nan")}, "exploration=nan"),
    ({"max_range": 0.0}, "max_range=0.0, expected a positive number"),
    ({"greedy_time": "fast"}, "greedy_time='fast', expected one of nfabian, authors"),
])
def test_bad_settings_give_one_line_errors(settings, message):
    with pytest.raises(ValueError, match="mcts planner") as error:
        MCTSPlanner(**settings)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_short_mission_on_the_coarse_tank(tank_world):
    field, noise, planner_rng = (np.random.default_rng(s) for s in np.random.SeedSequence([1, 0]).spawn(3))
    prior = mgp(tank_world.scene)
    result = run_mission(tank_world, MCTSPlanner(rollouts=60), prior, heat(tank_world.scene, field), 40.0, noise,
                         planner_rng)
    records = result.records
    times, traces = np.array([r["t"] for r in records]), np.array([r["trace"] for r in records])
    assert times[-1] <= 40.0 + 1e-9 and np.all(np.diff(times) > 0)
    assert np.all(np.diff(traces) <= 1e-9) and traces[-1] < 0.8 * traces[0]
    assert min(r["clearance"] for r in records) >= tank_world.radius
    assert max(r["replan"] for r in records) >= 1  # replanned at least once
    assert result.fallbacks == len(result.planner_notes)


def test_the_config_option_builds_the_planner():
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    conf = Path(__file__).resolve().parents[1] / "ipp" / "conf" / "planner" / "mcts.yaml"
    planner = instantiate(OmegaConf.load(conf))
    assert isinstance(planner, MCTSPlanner) and planner == MCTSPlanner()
