"""Coverage viewpoint sets (issue 13 item 1), the library switch (library=shell|lattice) and the greedy's TIME
(planner.greedy_time=nfabian|authors), against brute force and closed forms."""

import itertools
import math

import numpy as np
import pytest
import trimesh
from hydra import compose, initialize_config_module

from ipp.fields import heat
from ipp.map import GaussianMap
from ipp.mission import run_mission
from ipp.planners import CoveragePlanner, InformativePlanner, Objective, RandomPlanner, World
from ipp.planners.coverage import max_coverage, spiral_order
from ipp.priors import mgp
from ipp.scenes import CAMERA_MAX_RANGE, _grown_box, _scene
from ipp.sensors import Views
from ipp.viewpoints import lattice_poses


def box_mesh() -> trimesh.Trimesh:
    """A box on the ground, ~1.8 m facets."""
    mesh = trimesh.creation.box((6.0, 4.0, 5.0))
    mesh.apply_translation([0, 0, 2.5])
    return trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, max_edge=1.8))


@pytest.fixture(scope="module")
def box_world():
    """A scene without a ring lattice."""
    mesh = box_mesh()
    mapped = mesh.triangles_center[:, 2] > 1e-6
    return World.build(_scene("box", mesh, mapped, _grown_box(mesh.bounds, CAMERA_MAX_RANGE)))


def _seen(world, poses) -> np.ndarray:
    """(F,) mapped facets seen by ``poses`` (K, 4), queried from the camera directly (not the library's rows)."""
    seen = np.zeros(world.scene.n_facets, bool)
    seen[world.camera.views(world.scene, poses).facets] = True
    return seen & world.scene.mapped


def _rows_of(poses, candidates) -> np.ndarray:
    """Index of each of ``poses`` (K, 4) among ``candidates`` (L, 4); fails if one is not there."""
    distance = np.linalg.norm(poses[:, None] - candidates[None], axis=2)
    assert distance.min(axis=1).max() < 1e-9, "a pose that is not a candidate"
    return distance.argmin(axis=1)


# -- the three viewpoint sets ---------------------------------------------------------------------------

def test_cover_sees_everything_the_library_sees(tank_world):
    planner = CoveragePlanner(viewpoints="cover")
    poses, _ = planner.choose(tank_world, 120.0)
    union = _seen(tank_world, tank_world.library.poses)  # brute force: every library pose
    np.testing.assert_array_equal(_seen(tank_world, poses), union)
    assert planner.unobservable == np.count_nonzero(tank_world.scene.mapped & ~union)
    assert len(poses) < len(tank_world.library)
    route = planner.route(tank_world, tank_world.scene.start, 120.0)
    assert {tuple(p) for p in poses} <= {tuple(p) for p in route}  # every one is flown (the tour)


@pytest.mark.parametrize(("elapsed", "remaining"), [(0.0, 40.0), (10.0, 33.0), (0.0, 4.9)])
def test_budgeted_takes_floor_budget_times_frequency_viewpoints(tank_world, elapsed, remaining, monkeypatch):
    """B = elapsed + remaining of plan(): ⌊B·f⌋ library viewpoints (8, 8, 0 at f = 0.2 Hz), chosen by area."""
    planner = CoveragePlanner(viewpoints="budgeted")
    budgets = []
    choose = planner.choose
    monkeypatch.setattr(planner, "choose", lambda world, budget: budgets.append(budget) or choose(world, budget))
    expected = math.floor((elapsed + remaining) * tank_world.camera.frequency)
    if expected == 0:
        with pytest.raises(ValueError, match=r"budget=4.9 s has no image after the start's, expected a budget of at "
                                             r"least 1/f = 5 s"):
            planner.plan(tank_world, None, tank_world.scene.start, elapsed, remaining, np.random.default_rng(0))
        return
    trajectory = planner.plan(tank_world, None, tank_world.scene.start, elapsed, remaining, np.random.default_rng(0))
    assert budgets == [elapsed + remaining]
    poses, _ = choose(tank_world, budgets[0])
    assert len(poses) == expected
    rows = _rows_of(poses, tank_world.library.poses)
    reference = max_coverage(tank_world.library.views, tank_world.scene.mapped, tank_world.scene.areas, expected)
    np.testing.assert_array_equal(rows, reference)
    if not planner.notes:  # no collision repair: the waypoints are the start, the viewpoints and detours
        assert {tuple(p) for p in poses} <= {tuple(p) for p in trajectory.waypoints}
    assert planner.unobservable == np.count_nonzero(tank_world.scene.mapped & ~_seen(tank_world, poses))


def _views(sets: list[list[int]], n_facets: int) -> Views:
    indptr = np.concatenate([[0], np.cumsum([len(s) for s in sets])]).astype(np.int64)
    facets = np.array([f for s in sets for f in s], dtype=np.int64)
    return Views(indptr=indptr, facets=facets, distances=np.full(len(facets), 4.0), n_facets=n_facets)


def _area(sets, chosen, areas, mapped) -> float:
    seen = np.zeros(len(areas), bool)
    for c in chosen:
        seen[sets[c]] = True
    return float(areas[seen & mapped].sum())


def _best_area(sets, count, areas, mapped) -> float:
    """Exhaustive search over every subset of ``count`` poses."""
    return max(_area(sets, subset, areas, mapped) for subset in itertools.combinations(range(len(sets)), count))


def test_max_coverage_weighs_area_and_matches_exhaustive_search_on_a_tiny_instance():
    """Pose 0 sees the most facets (4 small ones) but poses 1 and 2 see the most area; facet 7 is not mapped
    (its area must not count: pose 4 would win). The best pair by exhaustive search is {1, 2}; a count-based
    greedy picks 0 first."""
    sets = [[0, 1, 2, 3], [4], [5, 6], [3, 5], [7, 1]]
    areas = np.array([0.5, 0.5, 0.5, 0.5, 3.0, 2.0, 1.0, 50.0])
    mapped = np.array([True] * 7 + [False])
    chosen = max_coverage(_views(sets, 8), mapped, areas, 2)
    assert sorted(chosen.tolist()) == [1, 2]
    assert _area(sets, chosen, areas, mapped) == _best_area(sets, 2, areas, mapped) == 6.0
    # Stops once everything visible is seen: 3 poses see every mapped facet, more add nothing.
    assert len(max_coverage(_views(sets, 8), mapped, areas, 5)) == 3
    assert len(max_coverage(_views(sets, 8), mapped, areas, 0)) == 0


def test_max_coverage_is_the_greedy_and_within_its_bound_of_exhaustive_search():
    """Random tiny instances: each pick is the pose adding the most unseen mapped area (a naive reference),
    and the area reaches at least 1 − (1 − 1/k)^k of the exhaustive optimum (Nemhauser et al.)."""
    rng = np.random.default_rng(3)
    optimal = 0
    for instance in range(30):
        n_facets, n_poses, count = 12, 7, 1 + instance % 4
        sets = [sorted(rng.choice(n_facets, rng.integers(1, 6), replace=False).tolist()) for _ in range(n_poses)]
        areas, mapped = rng.uniform(0.1, 2.0, n_facets), rng.uniform(size=n_facets) < 0.8
        chosen = max_coverage(_views(sets, n_facets), mapped, areas, count).tolist()
        reference, seen = [], np.zeros(n_facets, bool)
        while len(reference) < count:
            gains = [areas[[f for f in s if mapped[f] and not seen[f]]].sum() for s in sets]
            if max(gains) <= 0:
                break
            reference.append(int(np.argmax(gains)))
            seen[sets[reference[-1]]] = True
        assert chosen == reference
        best = _best_area(sets, count, areas, mapped)
        got = _area(sets, chosen, areas, mapped)
        assert (1 - (1 - 1 / count) ** count) * best - 1e-9 <= got <= best + 1e-9
        optimal += got >= best - 1e-9
    assert optimal >= 20, optimal  # greedy is exact on most tiny instances


def test_ring_is_the_scenes_coverage_lattice_in_a_spiral(tank_world):
    planner = CoveragePlanner(viewpoints="ring")
    poses, centre = planner.choose(tank_world, 120.0)
    ring = lattice_poses(tank_world.scene.info["coverage_lattice"])
    np.testing.assert_array_equal(poses, ring)  # all 32 poses, yaw facing the axis
    facing = -poses[:, :2] / np.linalg.norm(poses[:, :2], axis=1, keepdims=True)  # towards the axis
    np.testing.assert_allclose(np.column_stack([np.cos(poses[:, 3]), np.sin(poses[:, 3])]), facing, atol=1e-12)
    assert planner.unobservable == np.count_nonzero(tank_world.scene.mapped & ~_seen(tank_world, ring))
    route = planner.route(tank_world, tank_world.scene.start)
    np.testing.assert_array_equal(route[1:], ring[_rows_of(route[1:], ring)])
    assert np.all(np.diff(route[1:, 2]) >= 0)  # band by band, upward from the start at 4 m


def _authors_ring() -> np.ndarray:
    """The authors' 32 coverage poses in their order, written out by hand from DESIGN.md ("spiral order
    starting at 225° on the lowest band, first image at (−7.07, −7.07, 6)"): r = 10 m about the axis,
    heights 6/12/18/24 m, each band by increasing azimuth (45° steps) from where the last one ended, yaw
    facing the axis."""
    bands = [(6.0, [225, 270, 315, 0, 45, 90, 135, 180]),
             (12.0, [180, 225, 270, 315, 0, 45, 90, 135]),
             (18.0, [135, 180, 225, 270, 315, 0, 45, 90]),
             (24.0, [90, 135, 180, 225, 270, 315, 0, 45])]
    rows = [(10 * math.cos(math.radians(a)), 10 * math.sin(math.radians(a)), z, math.radians(a) - math.pi)
            for z, azimuths in bands for a in azimuths]
    return np.array(rows)


def test_ring_route_is_the_authors_32_poses_in_their_order(tank_world, small_tank):
    """Issue 24 item 11: the old spiral_order put the 225° pose above the start LAST in its band ((az − heading)
    mod 2π = 2π − ε), so the ring started at 270°. The route is the start, then the authors' list."""
    route = CoveragePlanner(viewpoints="ring").route(tank_world, small_tank.start)
    np.testing.assert_array_equal(route[0], small_tank.start)
    authors = _authors_ring()
    assert len(route) == 33, len(route)  # every pair of consecutive ring poses is in line of sight: no detour
    np.testing.assert_allclose(route[1:, :3], authors[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.cos(route[1:, 3] - authors[:, 3]), 1.0, rtol=0, atol=1e-12)  # yaw mod 2π
    np.testing.assert_allclose(route[1, :3], [-7.0710678, -7.0710678, 6.0], atol=1e-6)


@pytest.mark.parametrize("offset", [-1e-13, 0.0, 1e-13])
def test_spiral_order_starts_at_the_pose_at_the_starts_azimuth_whatever_its_last_bits(offset):
    """A start a few ulps either side of a ring pose's azimuth (the paper's −7.07 vs the ring's −7.0710678)
    begins the band at that pose; the old code sent it to the band's end for a negative offset."""
    ring = lattice_poses({"center": (0.0, 0.0), "radius": 10.0, "n_azimuths": 8, "heights": (6.0, 12.0)})
    angle = math.radians(225) + offset
    start = np.array([7.07 * math.cos(angle) * math.sqrt(2), 7.07 * math.sin(angle) * math.sqrt(2), 4.0])
    order = spiral_order(ring[:, :3], np.zeros(2), start, 6.0)
    azimuths = np.degrees(np.arctan2(ring[order, 1], ring[order, 0])) % 360
    np.testing.assert_allclose(azimuths, [225, 270, 315, 0, 45, 90, 135, 180, 180, 225, 270, 315, 0, 45, 90, 135],
                               atol=1e-9)


def test_viewpoint_sets_differ_in_what_they_leave_unseen(tank_world):
    """The shell's cover sees more of the tank than the authors' ring (the issue: 362 facets of 1963 unseen)."""
    unseen = {}
    for option in ("cover", "budgeted", "ring"):
        planner = CoveragePlanner(viewpoints=option)
        planner.choose(tank_world, 120.0)
        unseen[option] = planner.unobservable
    assert unseen["cover"] < unseen["ring"] and unseen["cover"] <= unseen["budgeted"]


# -- library=lattice ---------------------------------------------------------------------------------------

def test_lattice_library_is_the_scenes_48_ring_poses(lattice_world):
    np.testing.assert_array_equal(lattice_world.library.poses, lattice_poses(lattice_world.scene.info["lattice"]))
    assert len(lattice_world.library) == 48


@pytest.mark.parametrize("make", [lambda: InformativePlanner(iterations=0), RandomPlanner,
                                  lambda: CoveragePlanner(viewpoints="cover"),
                                  lambda: CoveragePlanner(viewpoints="budgeted")], ids=["ipp-greedy", "random",
                                                                                        "cover", "budgeted"])
def test_library_lattice_makes_every_planner_fly_only_lattice_poses(lattice_world, make, monkeypatch):
    """Every waypoint a planner hands to the flight check (before any collision repair) is the start or a
    pose of the 48-pose ring, over a whole mission (ipp: its greedy plan; CMA-ES moves positions freely)."""
    routes = []
    safe = World.safe_trajectory
    monkeypatch.setattr(World, "safe_trajectory", lambda self, waypoints: routes.append(waypoints) or
                        safe(self, waypoints))
    field, noise, planner_rng = (np.random.default_rng(s) for s in range(3))
    scene = lattice_world.scene
    run_mission(lattice_world, make(), mgp(scene), heat(scene, field), 40.0, noise, planner_rng)
    lattice = {tuple(np.round(p, 9)) for p in lattice_poses(scene.info["lattice"])}
    assert routes
    for route in routes:
        assert {tuple(np.round(p, 9)) for p in route[1:]} <= lattice


# -- greedy_time -------------------------------------------------------------------------------------------

def test_greedy_time_authors_is_distance_over_v_max_at_least_one_period(tank_world):
    start = tank_world.scene.start
    ends = tank_world.library.poses
    distance = np.linalg.norm(ends[:, :3] - start[:3], axis=1)
    authors = InformativePlanner(greedy_time="authors").greedy_times(tank_world, start, ends)
    np.testing.assert_array_equal(authors, np.maximum(distance / tank_world.limits.v_max, 5.0))
    ours = InformativePlanner().greedy_times(tank_world, start, ends)
    np.testing.assert_array_equal(ours, np.maximum(tank_world.travel_time(start, ends), 5.0))
    assert (ours != authors).any() and (authors > 5.0).any()  # the two rules differ where d / v_max > 5 s


def test_greedy_with_authors_time_picks_the_best_gain_per_authors_time(tank_world):
    """The first pick maximises I(c) / max(d / v_max, 5 s), I(c) computed independently with Objective."""
    scene, library, start = tank_world.scene, tank_world.library, tank_world.scene.start
    gmap = GaussianMap.from_prior(mgp(scene), scene.mapped)
    objective = Objective(tank_world, gmap, 0.0, 120.0, 100.0)
    reachable = np.flatnonzero(tank_world.reachable(start, 16.0))
    gains = np.array([objective.gain(*_noisy(tank_world, c)) for c in reachable])
    times = np.maximum(np.linalg.norm(library.positions[reachable] - start[:3], axis=1) / 4.0, 5.0)
    ours = np.maximum(tank_world.travel_time(start, library.poses[reachable]), 5.0)
    for rule, rule_times in (("authors", times), ("nfabian", ours)):
        route = InformativePlanner(waypoints=2, greedy_time=rule).greedy(tank_world, objective, start)
        assert _rows_of(route[1:], library.poses)[0] == reachable[np.argmax(gains / rule_times)], rule


def _noisy(world, c):
    facets, distances = world.library.views[c]
    return facets, world.camera.noise_var(distances)


# -- bad options ----------------------------------------------------------------------------------------

def test_bad_options_are_one_line_errors(small_tank, box_world):
    with pytest.raises(ValueError, match=r"^library.kind='cube', expected one of shell, lattice$"):
        World.build(small_tank, library_kind="cube")
    with pytest.raises(ValueError, match=r"^library=lattice: scene 'box' has no ring lattice \(lattice\), expected"):
        World.build(box_world.scene, library_kind="lattice")
    with pytest.raises(ValueError, match=r"^planner.viewpoints=ring: scene 'box' has no ring lattice"):
        CoveragePlanner(viewpoints="ring").route(box_world, box_world.library.poses[0])
    with pytest.raises(ValueError, match="viewpoints='all', expected one of cover, budgeted, ring"):
        CoveragePlanner(viewpoints="all")
    with pytest.raises(ValueError, match="greedy_time='fast', expected one of nfabian, authors"):
        InformativePlanner(greedy_time="fast")


def test_preflight_rejects_a_bad_library_kind_and_a_missing_ring(tmp_path):
    from ipp.preflight import InputError, preflight

    base = ["trials=1", "budget=5", "scene.facets=300", f"results_dir={tmp_path}", f"cache_dir={tmp_path / 'c'}"]
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose("config", [*base, "library.kind=cube"], return_hydra_config=True)
        with pytest.raises(InputError, match=r"^library.kind='cube', expected one of shell, lattice$"):
            preflight(cfg)
        for option in ("library=lattice", "planner=coverage"):
            assert preflight(compose("config", [*base, option], return_hydra_config=True)) == 1
        part = tmp_path / "part.stl"
        box_mesh().export(part)
        for option, message in (("library=lattice", "library=lattice: scene 'part' has no ring lattice"),
                                ("planner.viewpoints=ring", "planner.viewpoints=ring: scene 'part' has no ring")):
            cfg = compose("config", ["trials=1", "budget=5", "scene=file", f"scene.path={part}", "planner=coverage",
                                     f"results_dir={tmp_path}", f"cache_dir={tmp_path / 'c'}", option],
                          return_hydra_config=True)
            with pytest.raises(InputError, match=message):
                preflight(cfg)
