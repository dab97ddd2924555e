"""Issue 27 rows 1, 2 and 4: the authors' planner rules as switches, each against a small case of their rule.

The authors' code is hai-zhu/mGP_planner; the Fig. 4 commit 43d20e7 stores only the evaluation script
(eval/planning_method/planning_method_eval.m, which calls mGP_cmaes_full_function / mGP_random_function at l. 74 / 83)
and load_parameteres.m; the functions it calls were read in the published copy tud-amr/mGP_planner at commit 23238a0
(said so in each test). Line numbers are those of the files at the commit cited.
"""

from __future__ import annotations

import numpy as np
import pytest

from ipp.map import GaussianMap
from ipp.planners import InformativePlanner, Objective, RandomPlanner, World
from ipp.planners.informative import Candidate
from ipp.planners.objective import (
    OUTSIDE_BOX_UTILITY,
    WORST,
    ObjectiveRules,
    SwitchedObjective,
    facet_gain,
    mesh_node_values,
)
from ipp.planners.random import candidates
from ipp.priors import Prior, mgp
from ipp.trajectory import Trajectory


@pytest.fixture(scope="module")
def flat_map(lattice_world):
    """An identity prior (the random planner does not read the map)."""
    n = lattice_world.scene.n_facets
    return GaussianMap.from_prior(Prior("flat", np.full(n, 0.5), np.eye(n), 1.0, 0.0), lattice_world.scene.mapped)


def brute_force_candidates(world: World, pose: np.ndarray, max_range: float) -> set[int]:
    """The authors' candidate rule, by brute force: every lattice pose within range whose straight segment from
    ``pose`` clears the UAV radius at samples 1 cm apart (a zero-length segment: the pose itself)."""
    found = set()
    for index, end in enumerate(world.library.positions):
        length = float(np.linalg.norm(end - pose[:3]))
        if length > max_range + 1e-9:
            continue
        steps = np.linspace(0.0, 1.0, max(2, int(np.ceil(length / 0.01)) + 1))[:, None]
        if world.esdf(pose[:3] + steps * (end - pose[:3])).min() >= world.radius:
            found.add(index)
    return found


# -- row 4: planners.all.revisit_current ------------------------------------------------------------------------


@pytest.mark.parametrize("index", [0, 13, 30, 47])
def test_revisit_current_adds_exactly_the_pose_itself_to_the_authors_candidates(lattice_world, index):
    """hai-zhu/mGP_planner (read at tud-amr/mGP_planner 23238a0): planning/random_select_lattice_viewpoints.m
    l. 29–31 and planning/find_next_best_latticepoint.m l. 15–16 take every lattice pose with
    ``if_in_los(prev, eval) && norm(prev − eval) <= lattice_range`` — the current pose too (distance 0); the
    range is 12 m (load_parameteres.m l. 71 at 43d20e7). Brute force: a 1 cm sampled segment clearance."""
    pose = lattice_world.library.poses[index]
    expected = brute_force_candidates(lattice_world, pose, 12.0)
    assert index in expected and len(expected) > 2
    assert set(candidates(lattice_world, pose, 12.0, revisit_current=True)) == expected
    assert set(candidates(lattice_world, pose, 12.0, revisit_current=False)) == expected - {index}


def test_random_planner_re_picks_its_own_pose_as_often_as_any_other_candidate(lattice_world, flat_map):
    """The authors' random baseline (random_select_lattice_viewpoints.m l. 36, ``randi`` over the list) draws
    uniformly from the candidates, its own pose among them: with k candidates it re-picks it 1/k of the time
    (the issue's ~1/13 on the full tank). 200 one-step plans: the count is within 4 binomial σ of 200/k; without
    the switch (100 plans) it is 0."""
    index = 13
    start = lattice_world.library.poses[index]
    k = len(candidates(lattice_world, start, 12.0, revisit_current=True))
    counts = {}
    for revisit in (True, False):
        planner, rng = RandomPlanner(waypoints=2, max_range=12.0, revisit_current=revisit), np.random.default_rng(5)
        ends = [planner.plan(lattice_world, flat_map, start, 0.0, 120.0, rng).waypoints[-1]
                for _ in range(200 if revisit else 100)]
        counts[revisit] = sum(bool(np.allclose(end, start)) for end in ends)
    sigma = np.sqrt(200 * (1 / k) * (1 - 1 / k))
    assert abs(counts[True] - 200 / k) <= 4 * sigma, (counts, k)
    assert counts[False] == 0


def test_greedy_revisits_its_pose_when_its_view_is_the_one_left_to_map(lattice_world):
    """find_next_best_latticepoint.m l. 15–30 (tud-amr/mGP_planner 23238a0): the current pose's score is its
    gain / max(0 / v_max, 5 s), like any pose within 20 m. Hand-made case: a diagonal prior where only the
    facets the current pose sees are uncertain, so its own view has the largest gain (closed form Σ v²/(v + r))
    and, TIME being 5 s for every candidate, the greedy picks it — and with the switch off, the best other pose."""
    scene, library = lattice_world.scene, lattice_world.library
    index = 13
    own = library.views[index][0]
    variances = np.full(scene.n_facets, 1e-4)
    variances[own] = 1.0
    gmap = GaussianMap.from_prior(Prior("toy", np.full(scene.n_facets, 0.5), np.diag(variances), 1.0, 0.0),
                                  scene.mapped)
    objective = Objective(lattice_world, gmap, 0.0, 120.0, 100.0)
    eligible = candidates(lattice_world, library.poses[index], 12.0, revisit_current=True)

    def closed_form(c):
        facets, distances = library.views[c]
        noise = lattice_world.camera.noise_var(distances)
        keep = scene.mapped[facets]
        return float(np.sum(variances[facets][keep] ** 2 / (variances[facets][keep] + noise[keep])))

    gains = {int(c): closed_form(c) for c in eligible}
    assert max(gains, key=gains.get) == index
    for revisit, expected in ((True, index), (False, max((c for c in gains if c != index), key=gains.get))):
        planner = InformativePlanner(waypoints=2, max_range=12.0, greedy_time="authors", revisit_current=revisit)
        route = planner.greedy(lattice_world, objective, library.poses[index])
        np.testing.assert_array_equal(route[1], library.poses[expected])


# -- row 1: planners.ipp.flown ----------------------------------------------------------------------------------


class Spy:
    """Records every generation CMA-ES scores (one ``evaluate_many`` call per generation)."""

    def __init__(self, monkeypatch):
        self.generations: list[list] = []
        original = InformativePlanner.optimize_waypoints

        def spied(this, world, objective, start, initial, rng):
            inner = objective.evaluate_many

            def record(trajectories):
                scores = inner(trajectories)
                self.generations.append([(np.array(t.waypoints), s.utility) for t, s in zip(trajectories, scores,
                                                                                          strict=True)])
                return scores

            monkeypatch.setattr(objective, "evaluate_many", record)
            return original(this, world, objective, start, initial, rng)

        monkeypatch.setattr(InformativePlanner, "optimize_waypoints", spied)


def test_last_generation_flies_the_best_of_cmaes_last_generation_even_below_the_greedy_plan(tank_world, monkeypatch):
    """hai-zhu/mGP_planner (read at tud-amr/mGP_planner 23238a0): eval/mGP_cmaes_full_function.m l. 119–129 only
    displays the greedy plan's objective and flies ``path_optimized``, the first output of cmaes
    (planning/optimize_with_cmaes_inspect.m l. 45), which lib/cmaes/cmaes.m l. 1 documents as the "minimum search
    point of last iteration". Brute force: the spy's record of the last generation's scores; 1 iteration (10
    random candidates around the greedy plan) gives a case whose last generation is below the greedy plan."""
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    start = tank_world.library.poses[7]
    flown = {}
    for rule in ("best_seen", "last_generation"):
        spy = Spy(monkeypatch)
        planner = InformativePlanner(iterations=1, flown=rule)
        flown[rule] = planner.plan(tank_world, gmap, start, 0.0, 120.0, np.random.default_rng(3))
        (generation,) = spy.generations
        utilities = [u for _, u in generation]
        last = int(np.argmax(utilities))  # the first of equal maxima, as pycma ranks them
        assert planner.report.greedy.utility > utilities[last]  # the case the switch is about
        if rule == "last_generation":
            assert planner.report.chosen == "cmaes" and planner.notes == []
            np.testing.assert_allclose(flown[rule].waypoints, generation[last][0], rtol=0, atol=1e-12)
            assert planner.report.optimized.utility == utilities[last]
        else:
            assert planner.report.chosen == "greedy"
    assert not np.allclose(flown["best_seen"].waypoints[1:], flown["last_generation"].waypoints[1:])


def test_best_seen_flies_the_best_candidate_of_all_generations(tank_world, monkeypatch):
    """``best_seen`` over several generations still flies the best candidate of ALL generations (if it beats the
    greedy plan), not the last generation's: the spy's maximum over every generation."""
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    spy = Spy(monkeypatch)
    planner = InformativePlanner(iterations=6)
    trajectory = planner.plan(tank_world, gmap, tank_world.library.poses[7], 0.0, 120.0, np.random.default_rng(3))
    scored = [entry for generation in spy.generations for entry in generation]
    best = int(np.argmax([u for _, u in scored]))
    assert len(spy.generations) == 6 and planner.report.optimized.utility == scored[best][1]
    last_best = max(u for _, u in spy.generations[-1])
    assert scored[best][1] > last_best  # the two rules differ on this case
    if planner.report.chosen == "cmaes":
        np.testing.assert_allclose(trajectory.waypoints, scored[best][0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("failure", ["collides", "out_of_reach"])
def test_a_last_generation_plan_that_cannot_be_flown_falls_back_to_greedy_and_is_counted(tank_world, monkeypatch,
                                                                                          failure):
    """We keep one difference (issue 27): never fly a colliding plan or one ending where the next replan cannot
    leave. The authors fly it (mGP_cmaes_full_function.m l. 124–129); here the greedy plan is flown with one
    counted note."""
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    start = tank_world.library.poses[7]
    if failure == "collides":  # through the tank's axis
        end = np.array([-start[0], -start[1], start[2], 0.0])
        bad = np.vstack([start, [0.0, 0.0, start[2], 0.0], end, end])
    else:  # 1 m up, safe to fly, but (patched) no library viewpoint in line of sight of it
        bad = np.vstack([start, start + [0.0, 0.0, 1.0, 0.0], start + [0.0, 0.0, 1.0, 0.0]])
        reachable = World.reachable

        def blind_at_end(self, pose, max_range):
            found = reachable(self, pose, max_range)
            return found & False if np.allclose(pose[:3], bad[-1, :3]) else found

        monkeypatch.setattr(World, "reachable", blind_at_end)

    def fake(self, world, objective, start_, initial, rng):
        evaluation = objective(world.trajectory(bad))
        return Candidate(bad, evaluation), Candidate(bad, evaluation), 10

    monkeypatch.setattr(InformativePlanner, "optimize_waypoints", fake)
    planner = InformativePlanner(flown="last_generation")
    trajectory = planner.plan(tank_world, gmap, start, 0.0, 120.0, np.random.default_rng(0))
    assert planner.report.chosen == "greedy" and len(planner.notes) == 1
    assert planner.notes[0].startswith("CMA-ES abandoned, flew the greedy plan: its plan ")
    assert ("fails the flight check" in planner.notes[0]) == (failure == "collides")
    assert tank_world.is_safe(trajectory)


def test_flown_rejects_an_unknown_rule():
    with pytest.raises(ValueError, match=r"^ipp planner: flown='best', expected one of best_seen, last_generation$"):
        InformativePlanner(flown="best")



# -- row 2: planners.ipp.objective_* ----------------------------------------------------------------------------
# The authors' CMA-ES objective is planning/compute_objective_inspect.m (read at tud-amr/mGP_planner 23238a0; the
# Fig. 4 commit 43d20e7 stores its parameters, load_parameteres.m: safe_radius 0.6 l. 82, measurement_frequency
# 0.2 l. 91, use_threshold 1 and lower_threshold 0 l. 92-93, obj 'rate' l. 94).


ELAPSED = 4.0
"""s flown before the replan the objectives below score: the continuous clock's next image is 1 s into a trajectory."""


def switched(world: World, gmap, remaining: float = 120.0, **rules) -> SwitchedObjective:
    return SwitchedObjective(world, gmap, ELAPSED, remaining, 100.0, ObjectiveRules(**rules))


def paper(world: World, gmap, remaining: float = 120.0) -> Objective:
    return Objective(world, gmap, ELAPSED, remaining, 100.0)


@pytest.fixture(scope="module")
def tank_map(tank_world):
    return GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)


def route(world: World, *positions) -> Trajectory:
    """A trajectory through ``positions`` (x, y, z), each facing the tank's axis."""
    poses = [[x, y, z, np.arctan2(-y, -x)] for x, y, z in positions]
    return world.trajectory(np.array(poses, dtype=float))


def test_every_rule_ours_is_the_paper_objective_exactly(tank_world, tank_map):
    """The defaults are today's objective bit for bit (the golden test checks whole trials)."""
    trajectories = [route(tank_world, (-9, -9, 6), (-10, -4, 9)), route(tank_world, (-9, -9, 6), (9, 9, 6))]
    ours = paper(tank_world, tank_map).evaluate_many(trajectories)
    assert switched(tank_world, tank_map).evaluate_many(trajectories) == ours
    assert InformativePlanner().rules == ObjectiveRules() and ObjectiveRules().ours


def test_period_floor_divides_by_at_least_one_camera_period(tank_world, tank_map):
    """compute_objective_inspect.m l. 126-128: ``cost = max(get_trajectory_total_time(trajectory),
    1/measurement_frequency); obj_info = -gain/cost`` (1/f = 5 s). Hand case: a 3 m hop (T < 5 s) scores gain / 5 s,
    a long flight (T > 5 s) gain / T as ours."""
    for trajectory, short in ((route(tank_world, (-9, -9, 6), (-9, -6, 6)), True),
                              (route(tank_world, (-9, -9, 6), (-10, 4, 12)), False)):
        assert (trajectory.duration < 5.0) == short
        (ours,) = paper(tank_world, tank_map).evaluate_many([trajectory])
        (theirs,) = switched(tank_world, tank_map, period_floor=True).evaluate_many([trajectory])
        assert ours.collisions == 0 and theirs.gain == ours.gain > 0
        assert theirs.utility == ours.gain / max(trajectory.duration, 5.0)
        assert (theirs.utility < ours.utility) == short


def nearest_node_value(esdf, point: np.ndarray) -> float | None:
    """Brute force: the ESDF value at the grid node nearest ``point`` over every node, None when ``point`` lies more
    than half a spacing outside the grid (the authors' ``try ... catch continue`` on an index outside the grid)."""
    shape = np.array(esdf.values.shape)
    lower, upper = esdf.origin - esdf.resolution / 2, esdf.origin + esdf.resolution * (shape - 0.5)
    if np.any(point < lower) or np.any(point >= upper):
        return None
    axes = [esdf.origin[d] + esdf.resolution * np.arange(shape[d]) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    index = np.unravel_index(np.argmin(np.linalg.norm(grid - point, axis=-1)), tuple(shape))
    return float(esdf.values[index])


def test_authors_collision_rule_counts_1s_samples_at_the_nearest_mesh_voxel(tank_world, tank_map):
    """compute_objective_inspect.m l. 56-71: samples every ``coll_check_frequency = 1.0`` s (a period, l. 56-57),
    each looked up at its voxel of the mesh's ESDF (``idx = floor((resolution + pos - lower) / resolution)``, l. 61),
    skipped if the index is off the grid (l. 64-68), +10 when ``dis_val <= safe_radius`` (0.6 m, l. 69-70).
    Brute force: t = 0, 1, ... s and the nearest node over the whole grid. A flight through the tank collides under
    both rules, with their different counts and weights; a flight 0.3 m above the box floor, far from the tank,
    collides under ours only (the box and ground are no obstacles of theirs)."""
    crossing = route(tank_world, (-9, -9, 6), (0, 0, 8), (9, 9, 6))
    low = route(tank_world, (-10, -10, 2.3), (-10, -6, 2.3))
    for trajectory, hits_ours in ((crossing, True), (low, True)):
        times = np.arange(0.0, trajectory.duration + 1e-9, 1.0)
        values = [nearest_node_value(tank_world.esdf, p) for p in trajectory.evaluate(times)[:, :3]]
        expected = sum(v is not None and v <= 0.6 for v in values)
        (ours,) = paper(tank_world, tank_map).evaluate_many([trajectory])
        (theirs,) = switched(tank_world, tank_map, collision="authors").evaluate_many([trajectory])
        assert (ours.collisions > 0) == hits_ours
        assert theirs.collisions == expected and theirs.gain == ours.gain
        assert theirs.utility == ours.gain / trajectory.duration - 10.0 * expected
    assert switched(tank_world, tank_map, collision="authors").evaluate_many([crossing])[0].collisions > 0
    assert switched(tank_world, tank_map, collision="authors").evaluate_many([low])[0].collisions == 0
    # an index off the grid is skipped
    far = tank_world.esdf.origin - 10.0
    assert nearest_node_value(tank_world.esdf, far) is None
    assert len(mesh_node_values(tank_world.esdf, np.array([far, [-9.0, -9, 6]]))) == 1


def test_more_images_than_the_limit_scores_worst(tank_world, tank_map):
    """compute_objective_inspect.m l. 87-90: ``if (num_points_meas > 10) obj = Inf`` (minimised: the worst). Here
    the worst finite score (ranked last, not a non-finite fallback). Hand case: a flight taking n images scores
    WORST with the limit n - 1 and as ours with the limit n."""
    trajectory = route(tank_world, (-9, -9, 6), (-10, 4, 12), (4, 10, 16))
    objective = switched(tank_world, tank_map)
    n = len(objective.images(trajectory))
    assert n >= 3
    (ours,) = paper(tank_world, tank_map).evaluate_many([trajectory])
    (over,) = switched(tank_world, tank_map, max_images=n - 1).evaluate_many([trajectory])
    (at,) = switched(tank_world, tank_map, max_images=n).evaluate_many([trajectory])
    assert over.utility == WORST and np.isfinite(WORST) and at.utility == ours.utility
    with pytest.raises(ValueError, match=r"^ipp planner: objective_max_images=0, expected null or a positive"):
        ObjectiveRules(max_images=0)


def test_an_image_outside_the_box_scores_minus_100(tank_world, tank_map):
    """compute_objective_inspect.m l. 93-101: any image position outside the box (each coordinate against
    dim_*_env) returns ``obj = 100`` before the gain and the collision term are added. Hand case: a flight starting
    2 m beyond the box's x = 14 face (its first image, at t = 1 s, there) scores -100; ours counts the box face as a
    collision."""
    upper = tank_world.esdf.box[1]
    outside = route(tank_world, (upper[0] + 2.0, 0, 10), (11, 0, 10))
    assert switched(tank_world, tank_map).images(outside)[0, 0] > upper[0]
    inside = route(tank_world, (12, 0, 10), (11, 3, 10))
    (ours,) = paper(tank_world, tank_map).evaluate_many([outside])
    theirs = switched(tank_world, tank_map, outside_box="score_100").evaluate_many([outside, inside])
    assert ours.collisions > 0 and theirs[0].utility == OUTSIDE_BOX_UTILITY == -100.0
    assert theirs[1].utility == paper(tank_world, tank_map)(inside).utility


def test_images_past_the_budget_are_counted(tank_world, tank_map):
    """compute_objective_inspect.m l. 42-43: the measurement points are ``sample_trajectory(trajectory,
    1/measurement_frequency)`` over the whole trajectory, with no budget cut. Hand case: 4 s left, a flight of more
    than 10 s: ours keeps the image at t = 1 s only, theirs every image (1, 6, 11 s), its gain that of all of them."""
    trajectory = route(tank_world, (-9, -9, 6), (-10, 4, 12), (4, 10, 16))
    assert trajectory.duration > 10.0
    dropped = switched(tank_world, tank_map, remaining=4.0)
    counted = switched(tank_world, tank_map, remaining=4.0, past_budget="counted")
    everything = paper(tank_world, tank_map, 1e9)
    assert len(dropped.images(trajectory)) == 1 and len(counted.images(trajectory)) >= 3
    np.testing.assert_array_equal(counted.images(trajectory), everything.images(trajectory))
    (theirs,) = counted.evaluate_many([trajectory])
    assert theirs.gain == everything.information(everything.images(trajectory))
    assert theirs.gain > dropped.evaluate_many([trajectory])[0].gain


def kalman_diagonal_drop(cov: np.ndarray, facets: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """diag(P⁻) − diag(P⁺) after fusing each reading (facet, noise variance) in turn by the scalar Kalman update
    (the authors' predict_map_var_update, one reading at a time): the reference of the gain's facets."""
    before, cov = np.diag(cov).copy(), cov.copy()
    for facet, r in zip(facets, noise, strict=True):
        column = cov[:, facet].copy()
        cov -= np.outer(column, column) / (column[facet] + r)
    return before - np.diag(cov)


def test_gain_facets_authors_sums_the_facets_of_non_negative_mean_and_the_greedy_all(tank_world, small_tank):
    """compute_objective_inspect.m l. 78-84 and 114-122: with ``use_threshold`` (1, and ``lower_threshold`` 0,
    load_parameteres.m l. 92-93 at 43d20e7) the CMA-ES gain is Σ diag(P) before minus after over the facets whose
    CURRENT mean is >= 0 (``find(faces_map.m >= lower_threshold)``, taken before the predicted updates); the greedy's
    (planning/find_next_best_latticepoint.m l. 5, 19, 21) is ``trace(P)`` before minus after, all facets. Brute force:
    sequential scalar Kalman updates of the full covariance; tolerance 1e-9 relative."""
    world = tank_world
    prior = mgp(small_tank)
    mean = 0.5 - small_tank.centers[:, 2] / 10.0  # negative above z = 5 m
    gmap = GaussianMap(mean, prior.cov, small_tank.mapped)
    assert (mean < 0).any() and (mean >= 0).any()
    objective = switched(world, gmap, gain_facets="authors")
    poses = np.array([[-9.0, -9, 6, np.pi / 4], [-9, 9, 12, -np.pi / 4]])
    views = world.camera.views(small_tank, poses)
    noise = world.camera.noise_var(views.distances)
    drop = kalman_diagonal_drop(prior.cov, views.facets, noise)
    theirs = objective.gain(views.facets, noise)
    np.testing.assert_allclose(theirs, drop[mean >= 0].sum(), rtol=1e-9)
    np.testing.assert_allclose(objective.greedy_gain(views.facets, noise), drop.sum(), rtol=1e-9)
    ours = switched(world, gmap)
    np.testing.assert_allclose(ours.gain(views.facets, noise), drop[small_tank.mapped].sum(), rtol=1e-9)
    assert ours.greedy_gain is ours.gain
    # the planner's greedy scores with the greedy's gain: the route is that of a map whose mapped mask is all facets
    planner = InformativePlanner(waypoints=3, objective_gain_facets="authors")
    everything = paper(world, GaussianMap(mean, prior.cov, np.ones(small_tank.n_facets, bool)))
    start = world.library.poses[7]
    np.testing.assert_array_equal(planner.greedy(world, objective, start),
                                  InformativePlanner(waypoints=3).greedy(world, everything, start))


def test_objective_rules_reject_bad_values_in_one_line():
    with pytest.raises(ValueError, match=r"^ipp planner: objective_collision='voxel', expected one of paper, authors$"):
        InformativePlanner(objective_collision="voxel")
    with pytest.raises(ValueError, match=r"^ipp planner: objective_period_floor=1, expected true or false$"):
        ObjectiveRules(period_floor=1)
    with pytest.raises(ValueError, match=r"gain over other facets than the mapped ones needs map=dense"):
        facet_gain(object(), np.ones(3, bool), "planners.ipp.objective_gain_facets=authors")


def test_gain_facets_authors_with_a_low_rank_map_is_refused_before_any_trial(tmp_path):
    """The pre-flight names the setting and the map it needs, in one line (nothing runs)."""
    from hydra import compose, initialize_config_module

    from ipp.preflight import InputError, _check_job

    overrides = ["planner=ipp", "scene.facets=400", f"results_dir={tmp_path}", "map=lowrank",
                 "planners.ipp.objective_gain_facets=authors"]
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=overrides)
    line = r"^planner.objective_gain_facets=authors needs map=dense .*, got map=lowrank$"
    with pytest.raises(InputError, match=line):
        _check_job(cfg, {})
    assert not any(tmp_path.iterdir())
