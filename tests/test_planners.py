"""Planners (paper §IV-D, §V-A) and the receding-horizon mission (§IV-A)."""

import itertools
import os

import numpy as np
import pytest
import trimesh

from ipp.fields import heat
from ipp.map import GaussianMap
from ipp.mission import run_mission
from ipp.planners import PLANNERS, CoveragePlanner, InformativePlanner, Objective, RandomPlanner, World
from ipp.planners.base import COLLISION_SPACING
from ipp.planners.coverage import set_cover, spiral_order, tour_order
from ipp.priors import Prior, identity, mgp
from ipp.scenes import CAMERA_MAX_RANGE, _grown_box, _scene

FAST_IPP = {"iterations": 4}  # CMA-ES is the slow part; its full 45 iterations run in the claim sweep
CMAES_ITERATIONS = 20  # measured: beats greedy on 13 of 16 replans (median x1.23; a sign-flipped CMA-ES 4, x0.86)


@pytest.fixture(scope="module")
def l_block():
    """A small non-convex scene: an L-shaped block standing on the ground, ~1.5 m facets."""
    arm = trimesh.creation.box((12.0, 4.0, 6.0))
    arm.apply_translation([0.0, -4.0, 3.0])
    leg = trimesh.creation.box((4.0, 12.0, 6.0))
    leg.apply_translation([-4.0, 0.0, 3.0])
    mesh = trimesh.boolean.union([arm, leg], engine="manifold")
    vertices, faces = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=2.4)
    mesh = trimesh.Trimesh(vertices, faces)
    mapped = mesh.triangles_center[:, 2] > 1e-6
    return _scene("l-block", mesh, mapped, _grown_box(mesh.bounds, CAMERA_MAX_RANGE))


@pytest.fixture(scope="module")
def l_world(l_block):
    return World.build(l_block)


def streams(trial=0):
    field, noise, planner = (np.random.default_rng(s) for s in np.random.SeedSequence([1, trial]).spawn(3))
    return field, noise, planner


def make_planner(name):
    return PLANNERS[name](**(FAST_IPP if name == "ipp" else {}))


@pytest.mark.parametrize("name", ["ipp", "coverage", "random"])
@pytest.mark.parametrize("world_name", ["tank_world", "l_world"])
def test_every_planner_flies_a_short_mission_within_budget_and_clear_of_obstacles(name, world_name, request):
    world = request.getfixturevalue(world_name)
    field, noise, planner_rng = streams()
    truth = heat(world.scene, field)
    prior = mgp(world.scene)
    result = run_mission(world, make_planner(name), prior, truth, 30.0, noise, planner_rng)
    records = result.records
    times = np.array([r["t"] for r in records])
    assert times[0] == 0.0 and np.all(np.diff(times) > 0)
    assert times[-1] <= 30.0 + 1e-9
    np.testing.assert_allclose(np.diff(times), world.camera.period, atol=1e-6)  # a 0.2 Hz clock, never reset
    assert min(r["clearance"] for r in records) >= world.radius
    traces = np.array([r["trace"] for r in records])
    assert np.all(np.diff(traces) <= 1e-9) and traces[-1] < traces[0]
    lengths = np.array([r["path_length"] for r in records])
    assert np.all(np.diff(lengths) >= -1e-9) and lengths[-1] > 0
    assert np.mean([r["n_seen"] > 0 for r in records]) > 0.5  # images between waypoints may see nothing
    # Snapshots: after the first image, the last image at or before mid-budget, and the end.
    assert [result.snapshots[k][0] for k in ("start", "middle", "end")] == [0.0, 15.0, records[-1]["t"]]
    np.testing.assert_array_equal(result.snapshots["end"][2], result.final_map.variance)
    assert result.snapshots["end"][2].sum() <= result.snapshots["start"][2].sum()
    path = result.path
    assert path[0, 0] == 0.0 and np.all(np.diff(path[:, 0]) > 0) and path[-1, 0] <= 30.0 + 1e-9
    assert path.shape[1] == 5
    np.testing.assert_allclose(path[0, 1:4], [records[0][k] for k in "xyz"], atol=1e-9)


@pytest.mark.parametrize("name", ["ipp", "random"])
def test_same_seed_gives_identical_records(tank_world, name):
    prior = mgp(tank_world.scene)
    runs = []
    for _ in range(2):
        field, noise, planner_rng = streams(3)
        truth = heat(tank_world.scene, field)
        runs.append(run_mission(tank_world, make_planner(name), prior, truth, 25.0, noise, planner_rng).records)
    strip = [[{k: v for k, v in r.items() if k != "plan_s"} for r in run] for run in runs]
    assert strip[0] == strip[1]


def test_cmaes_improves_the_greedy_objective_over_many_real_replans(tank_world):
    """CMA-ES (§IV-D.3) must find better trajectories than its greedy start on most replans: measured on real
    replans from 16 library poses of the small tank, at 2 points of the mission clock. A broken optimiser
    (wrong sign, decoding, bounds or ranking) would rarely beat the greedy plan; a sound one does on most."""
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    planner = InformativePlanner(iterations=CMAES_ITERATIONS)
    library = tank_world.library
    greedy, optimized, flown = [], [], []
    for k, index in enumerate(np.linspace(0, len(library) - 1, 16).astype(int)):
        elapsed = 0.0 if k % 2 == 0 else 47.0
        trajectory = planner.plan(tank_world, gmap, library.poses[index], elapsed, 120.0 - elapsed,
                                  np.random.default_rng(k))
        greedy.append(planner.report.greedy.utility)
        optimized.append(planner.report.optimized.utility)
        flown.append(Objective(tank_world, gmap, elapsed, 120.0 - elapsed, planner.collision_weight)(trajectory))
        assert planner.report.evaluations == CMAES_ITERATIONS * 10  # pycma's default population for 9-D is 10
    greedy, optimized = np.array(greedy), np.array(optimized)
    assert np.mean(optimized > greedy) >= 0.7, np.round(optimized / greedy, 3)
    assert np.median(optimized / greedy) >= 1.1, np.round(optimized / greedy, 3)
    assert all(f.collisions == 0 for f in flown)


def test_cmaes_leaves_global_numpy_state_alone_and_writes_nothing(tank_world, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    before = np.random.get_state()[1].copy()  # noqa: NPY002 -- the legacy global state is what we guard
    InformativePlanner(iterations=3).plan(tank_world, gmap, tank_world.scene.start, 0.0, 60.0,
                                          np.random.default_rng(0))
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    assert os.listdir(tmp_path) == []  # no outcmaes/ or any other file


def test_planners_never_mutate_the_map(tank_world):
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    mean, cov = gmap.mean.copy(), gmap.cov.copy()
    for name in PLANNERS:
        make_planner(name).plan(tank_world, gmap, tank_world.scene.start, 0.0, 60.0, np.random.default_rng(0))
    np.testing.assert_array_equal(gmap.mean, mean)
    np.testing.assert_array_equal(gmap.cov, cov)


def test_greedy_picks_the_analytically_best_first_viewpoint(tank_world):
    """A diagonal prior with one facet far more uncertain than the rest: on a diagonal map the gain of a
    view is Σ v²/(v + r) over its facets, so the best first pick is known in closed form."""
    scene, library = tank_world.scene, tank_world.library
    start = scene.start
    reachable = np.flatnonzero(tank_world.reachable(start, 16.0))
    target = library.views[reachable[len(reachable) // 2]][0][0]  # a facet some reachable view sees
    variances = np.full(scene.n_facets, 0.01)
    variances[target] = 50.0
    prior = Prior("toy", np.full(scene.n_facets, 0.5), np.diag(variances), 0.01, 0.0)
    gmap = GaussianMap.from_prior(prior, scene.mapped)
    objective = Objective(tank_world, gmap, 0.0, 120.0, 100.0)
    route = InformativePlanner(waypoints=2).greedy(tank_world, objective, start)

    def closed_form(c):
        facets, distances = library.views[c]
        noise = tank_world.camera.noise_var(distances)
        keep = scene.mapped[facets]
        return np.sum(variances[facets][keep] ** 2 / (variances[facets][keep] + noise[keep]))

    times = np.maximum(tank_world.travel_time(start, library.poses[reachable]), tank_world.camera.period)
    best = reachable[np.argmax([closed_form(c) / t for c, t in zip(reachable, times, strict=True)])]
    assert target in library.views[best][0]
    np.testing.assert_array_equal(route[1], library.poses[best])


def test_objective_gain_equals_fusing_each_image_in_turn(tank_world):
    """The fast trajectory gain against the sequential reference: fuse each image's covariance update."""
    gmap = GaussianMap.from_prior(identity(tank_world.scene, trace=900.0), tank_world.scene.mapped)
    objective = Objective(tank_world, gmap, 2.0, 120.0, 100.0)
    trajectory = tank_world.trajectory(tank_world.library.poses[[0, 5, 9, 14]])
    poses = objective.images(trajectory)
    assert len(poses) >= 3
    reference = gmap.copy()
    for pose in poses:
        facets, distances = tank_world.camera.views(tank_world.scene, pose[None])[0]
        reference.fuse_covariance(facets, tank_world.camera.noise_var(distances))
    assert objective.information(poses) == pytest.approx(gmap.trace() - reference.trace(), rel=1e-9)


def test_objective_scores_a_batch_exactly_as_one_at_a_time(tank_world):
    """evaluate_many shares one ESDF and one visibility query across a CMA-ES generation; each score must
    equal the trajectory scored alone, including a colliding one and one whose images lie past the budget."""
    gmap = GaussianMap.from_prior(identity(tank_world.scene, trace=900.0), tank_world.scene.mapped)
    objective = Objective(tank_world, gmap, 2.0, 12.0, 100.0)
    poses = tank_world.library.poses
    inside = np.append(tank_world.scene.centers[0], 0.0)  # a waypoint on the surface: collides
    trajectories = [tank_world.trajectory(poses[[0, 5, 9, 14]]), tank_world.trajectory(poses[[3, 4]]),
                    tank_world.trajectory(np.vstack([poses[1], inside, poses[20]]))]
    batch = objective.evaluate_many(trajectories)
    alone = [objective.evaluate_many([t])[0] for t in trajectories]
    assert batch == alone
    for trajectory, evaluation in zip(trajectories, batch, strict=True):  # against the pieces, queried directly
        clearance = tank_world.esdf(trajectory.dense_positions(spacing=COLLISION_SPACING))
        assert evaluation.collisions == np.count_nonzero(clearance < tank_world.radius)
        assert evaluation.clearance == clearance.min()
        assert evaluation.gain == objective.information(objective.images(trajectory))
        penalty = 100.0 * evaluation.collisions
        assert evaluation.utility == pytest.approx(evaluation.gain / trajectory.duration - penalty)
    assert batch[2].collisions > 0 and batch[0].gain > 0 and batch[1].gain > 0
    assert len(objective.images(trajectories[0])) < len(trajectories[0].measurement_poses(0.2, 3.0)[0])  # cut at B


def test_set_cover_sees_every_observable_facet(tank_world):
    chosen, unobservable = set_cover(tank_world.library.views, tank_world.scene.mapped)
    seen = np.zeros(tank_world.scene.n_facets, bool)
    for pose in chosen:
        seen[tank_world.library.views[pose][0]] = True
    observable = np.zeros_like(seen)
    observable[tank_world.library.views.facets] = True
    mapped = tank_world.scene.mapped
    np.testing.assert_array_equal(seen & mapped, observable & mapped)
    assert unobservable == np.count_nonzero(mapped & ~observable)
    assert len(chosen) < len(tank_world.library)


def test_tank_coverage_flies_the_authors_32_viewpoint_spiral(tank_world):
    """Like the authors' sweep: 8 azimuths × heights 6/12/18/24 m, band by band from the start's height."""
    route = CoveragePlanner(viewpoints="ring").route(tank_world, tank_world.scene.start)
    lattice = set(np.round(tank_world.scene.info["coverage_lattice"]["heights"], 6))
    heights = route[1:, 2]
    assert len(route) == 33 and set(np.round(heights, 6)) == lattice
    assert np.all(np.diff(heights) >= 0)  # one band after the other, upward from the start at 4 m
    np.testing.assert_allclose(np.hypot(route[1:, 0], route[1:, 1]), 10.0, atol=1e-9)


def test_spiral_order_sweeps_bands_then_azimuths():
    angles = np.deg2rad([0, 90, 180, 270])
    ring = np.column_stack([10 * np.cos(angles), 10 * np.sin(angles)])
    positions = np.vstack([np.column_stack([ring, np.full(4, z)]) for z in (12.0, 6.0)])
    order = spiral_order(positions, np.zeros(2), np.array([10.0, -0.1, 6.0, 0.0]), band=6.0)
    np.testing.assert_array_equal(order, [4, 5, 6, 7, 3, 0, 1, 2])  # low band first, then continue round


def _open_tour_length(distances, tour):
    path = [0, *tour]
    return sum(distances[a, b] for a, b in zip(path[:-1], path[1:], strict=True))


def test_two_opt_tour_against_brute_force_on_small_instances():
    """tour_order against every permutation (n <= 8 nodes): a permutation of 1..n-1, never longer than
    nearest neighbour, a 2-opt local optimum (no reversal of any stretch, the last included, shortens
    it; all tried by brute force), and optimal on most random instances."""
    rng = np.random.default_rng(0)
    optimal = 0
    for instance in range(40):
        n = 5 + instance % 4
        points = rng.uniform(0, 30, (n, 2))
        distances = np.linalg.norm(points[:, None] - points[None], axis=2)
        order = list(tour_order(distances))
        assert sorted(order) == list(range(1, n))
        length = _open_tour_length(distances, order)
        best = min(_open_tour_length(distances, p) for p in itertools.permutations(range(1, n)))
        assert best - 1e-9 <= length
        nearest, left = [0], set(range(1, n))
        while left:
            nearest.append(min(left, key=lambda j: distances[nearest[-1], j]))
            left.remove(nearest[-1])
        assert length <= _open_tour_length(distances, nearest[1:]) + 1e-9
        for i in range(len(order)):
            for j in range(i + 1, len(order)):
                moved = order[:i] + order[i:j + 1][::-1] + order[j + 1:]
                assert _open_tour_length(distances, moved) >= length - 1e-9, (instance, i, j)
        optimal += length <= best + 1e-9
    assert optimal >= 30, optimal


@pytest.mark.parametrize(("make", "message"), [
    (lambda: InformativePlanner(waypoints=1), "waypoints=1, expected at least 2"),
    (lambda: InformativePlanner(sigma=0.0), "sigma=0.0, expected a positive number"),
    (lambda: CoveragePlanner(order="zigzag"), "order='zigzag', expected one of auto, spiral, tour"),
    (lambda: CoveragePlanner(viewpoints="all"), "viewpoints='all', expected one of cover, budgeted, ring"),
    (lambda: InformativePlanner(greedy_time="fast"), "greedy_time='fast', expected one of nfabian, authors"),
    (lambda: RandomPlanner(max_range=-1.0), "max_range=-1.0, expected a positive number"),
])
def test_bad_planner_settings(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_bad_budget(tank_world):
    field, noise, planner_rng = streams()
    with pytest.raises(ValueError, match="budget=0.0, expected a positive flight time"):
        run_mission(tank_world, RandomPlanner(), mgp(tank_world.scene), heat(tank_world.scene, field), 0.0,
                    noise, planner_rng)


def _cmaes_raises(monkeypatch, error):
    """Make every CMA-ES candidate's decoding raise ``error`` (the greedy plan is untouched)."""
    def broken(self, world, start, x):
        raise error
    monkeypatch.setattr(InformativePlanner, "_decode", broken)


def test_a_programming_error_in_cmaes_fails_the_plan_instead_of_falling_back(tank_world, monkeypatch):
    _cmaes_raises(monkeypatch, ValueError("shapes (3,) and (4,) not aligned"))  # a shape bug, not numerics
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    with pytest.raises(ValueError, match="not aligned"):
        InformativePlanner(**FAST_IPP).plan(tank_world, gmap, tank_world.scene.start, 0.0, 60.0,
                                            np.random.default_rng(0))
    field, noise, planner_rng = streams()
    with pytest.raises(ValueError, match="not aligned"):
        run_mission(tank_world, InformativePlanner(**FAST_IPP), mgp(tank_world.scene), heat(tank_world.scene, field),
                    15.0, noise, planner_rng)


def test_a_failed_cholesky_in_cmaes_falls_back_to_greedy_and_every_fallback_is_counted(tank_world, monkeypatch):
    _cmaes_raises(monkeypatch, np.linalg.LinAlgError("Matrix is not positive definite"))
    field, noise, planner_rng = streams()
    planner = InformativePlanner(**FAST_IPP)
    result = run_mission(tank_world, planner, mgp(tank_world.scene), heat(tank_world.scene, field), 40.0, noise,
                         planner_rng)
    replans = max(r["replan"] for r in result.records)
    abandoned = [note for note in result.planner_notes if "CMA-ES abandoned" in note]
    assert [note.split(":")[0] for note in abandoned] == [f"replan {k}" for k in range(1, replans + 1)]
    assert all("LinAlgError: Matrix is not positive definite" in note for note in abandoned)
    assert result.fallbacks == len(result.planner_notes) >= replans  # plus any collision repairs
    assert planner.report.chosen == "greedy" and planner.report.optimized is None


def test_collision_repairs_of_every_planner_are_counted_by_the_mission(tank_world):
    """Each planner's own fallback lines (``notes``) reach the mission's notes, one per fallback, in order."""
    repairs = 0
    for name in PLANNERS:
        planner, seen = make_planner(name), []
        plan = planner.plan

        def recording(*args, plan=plan, planner=planner, seen=seen):
            trajectory = plan(*args)
            seen.extend(planner.notes)
            assert tank_world.is_safe(trajectory)
            return trajectory

        planner.plan = recording
        field, noise, planner_rng = streams(2)
        result = run_mission(tank_world, planner, mgp(tank_world.scene), heat(tank_world.scene, field), 40.0, noise,
                             planner_rng)
        assert [note.split(": ", 1)[1] for note in result.planner_notes] == seen
        assert result.fallbacks == len(seen)
        repairs += sum(note.startswith(("trajectory re", "greedy plan: trajectory re")) for note in seen)
    assert repairs > 0  # the random planner's polynomials bulge into obstacles now and then


def _toward_obstacle(world: World, start: np.ndarray, clearance: float) -> np.ndarray:
    """The point on the segment from ``start`` (4,) toward the mesh centre where the ESDF equals ``clearance``
    (bisection to 1e-6 m), with ``start``'s yaw."""
    target = np.append(world.scene.centers.mean(axis=0)[:2], start[2])
    near, far = 0.0, 1.0
    for _ in range(60):
        mid = 0.5 * (near + far)
        point = start[:3] + mid * (target - start[:3])
        near, far = (mid, far) if world.esdf(point[None])[0] > clearance else (near, mid)
    return np.append(start[:3] + near * (target - start[:3]), start[3])


def _far_from_the_library(world: World, distance: float) -> np.ndarray:
    """A free pose (4,) of the flight box (clearance > 1 m) farther than ``distance`` from every library viewpoint:
    the farthest node of a 25³ grid."""
    lower, upper = world.esdf.box
    axes = [np.linspace(lo + 0.7, hi - 0.7, 25) for lo, hi in zip(lower, upper, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    far = np.linalg.norm(grid[:, None] - world.library.positions[None], axis=2).min(axis=1)
    pick = np.argmax(np.where(world.esdf(grid) > 1.0, far, -np.inf))
    assert far[pick] > distance
    return np.append(grid[pick], 0.0)


@pytest.mark.parametrize("name", ["ipp", "random"])
def test_a_start_with_nowhere_to_go_is_one_clear_error(tank_world, name):
    planner = (InformativePlanner(**FAST_IPP, max_range=8.0) if name == "ipp"
               else RandomPlanner(max_range=8.0))
    start = _far_from_the_library(tank_world, 8.0)
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    with pytest.raises(RuntimeError, match=rf"^{name} planner: no library viewpoint within max_range 8 m and in "
                                           r"line of sight of \["):
        planner.plan(tank_world, gmap, start, 0.0, 60.0, np.random.default_rng(0))


@pytest.mark.parametrize("where", ["near the mesh", "beyond max_range"])
def test_a_cmaes_plan_ending_where_the_next_replan_cannot_leave_is_not_flown(tank_world, monkeypatch, where):
    """Regression (airliner sweep, commit 3f73a48: "ipp planner: no library viewpoint in line of sight of [-39.27
    -34.61 17.18]"): CMA-ES moves the last waypoint too, and a plan ending more than max_range from every library
    viewpoint, or 0.6–0.617 m from an obstacle (every segment's samples must clear the radius by √3·FINE_STEP/2),
    passed the flight check, but the next replan had nowhere to go and the trial failed."""
    from ipp.geometry import departure_clearance, line_of_sight_many
    from ipp.planners.base import Evaluation
    from ipp.planners.informative import Candidate

    start, planner = tank_world.scene.start, InformativePlanner(**FAST_IPP, max_range=8.0)  # the box is small
    if where == "near the mesh":
        end = _toward_obstacle(tank_world, start, tank_world.radius + 0.008)
        assert tank_world.radius < tank_world.esdf(end[None, :3])[0] < departure_clearance(tank_world.radius)
        assert not line_of_sight_many(tank_world.esdf, end[:3], tank_world.library.positions).any()
    else:
        end = _far_from_the_library(tank_world, planner.max_range)
    assert tank_world.reachable(start, planner.max_range).any()  # from the start: yes

    def ends_there(self, world, objective, start_, initial, rng):
        found = Candidate(np.vstack([start_, end]), Evaluation(1e9, 1e9, 1.0, 0, 1.0))
        return found, found, 1  # the best seen and the best of the last generation
    monkeypatch.setattr(InformativePlanner, "optimize_waypoints", ends_there)
    monkeypatch.setattr(World, "clearance", lambda self, trajectory, until=None: self.radius)  # passes the check
    gmap = GaussianMap.from_prior(mgp(tank_world.scene), tank_world.scene.mapped)
    trajectory = planner.plan(tank_world, gmap, start, 0.0, 60.0, np.random.default_rng(0))
    assert planner.report.chosen == "greedy"
    (note,) = [n for n in planner.notes if "CMA-ES abandoned" in n]
    assert "where no library viewpoint is within max_range 8 m and in line of sight" in note
    last = trajectory.evaluate(np.array([trajectory.duration]))[0]
    assert tank_world.reachable(last, planner.max_range).any()  # the greedy plan ends where it can go on
