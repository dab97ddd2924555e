"""Issue 27 rows 6, 3 and 5: the authors' facet centres, facet-to-facet distances and trajectory end constraints,
each a switch (``scene.facet_center``, ``geodesic.facet_distance``, ``trajectory.end_constraints.*``) checked
against a hand-computed or brute-force case of the authors' rule.

The authors' code is cited by repository, commit, file and line. The Fig. 4 commit 43d20e7 of hai-zhu/mGP_planner
stores load_parameteres.m (read there) but not the pre-processing scripts; those are cited at the commit read
(85f92c6), line numbers those of the file at that commit."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pygeodesic.geodesic as pygeodesic
import pytest

from ipp import geodesic
from ipp.cache import content_hash
from ipp.scenes import Scene, SceneError, cylinder_tank, facet_centers
from ipp.trajectory import EndConstraints, Trajectory

# -- row 6: scene.facet_center=centroid|incenter ------------------------------------------------------------------


def test_incenter_is_the_inscribed_circles_centre():
    """The authors take facet centres with MATLAB's ``incenter(TR)``: hai-zhu/mGP_planner@43d20e7
    load_parameteres.m l. 52 ``map_parameters.F_center = incenter(TR)`` (the centres every planning and sensing
    function reads), and pre_processing/compute_face_geodesic_distance.m l. 22 (85f92c6) for the distances.
    Hand-computed: the 3-4-5 right triangle at the origin has inradius (3 + 4 − 5) / 2 = 1, so its incenter is (1, 1);
    its centroid is (4/3, 1). An equilateral triangle's incenter is its centroid; a triangle shrunk to a point has
    that point."""
    vertices = np.array([[0.0, 0, 0], [4, 0, 0], [0, 3, 0], [0, 0, 1], [2, 0, 1], [1, np.sqrt(3), 1],
                         [5, 5, 5]])
    faces = np.array([[0, 1, 2], [3, 4, 5], [6, 6, 6]])
    incenters = facet_centers(vertices, faces, "incenter")
    np.testing.assert_allclose(incenters[0], [1.0, 1.0, 0.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(incenters[1], [1.0, np.sqrt(3) / 3, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(incenters[2], [5.0, 5.0, 5.0])
    np.testing.assert_allclose(facet_centers(vertices, faces)[0], [4 / 3, 1.0, 0.0], rtol=0, atol=1e-15)
    # the inradius: the incenter is 1 from every side line of the 3-4-5 triangle (x = 0, y = 0, 3x + 4y = 12)
    x, y, _ = incenters[0]
    np.testing.assert_allclose([x, y, (12 - 3 * x - 4 * y) / 5], 1.0, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match=r"scene.facet_center='middle', expected one of centroid, incenter"):
        facet_centers(vertices, faces, "middle")


@pytest.fixture(scope="module")
def small_tank() -> Scene:
    return cylinder_tank(facets=200)


def test_scene_centres_and_keys_follow_the_rule(small_tank):
    """The centres every user reads (range, noise, visibility, field value: ``Scene.centers``) follow the rule, and
    the scene's cache keys change with it, so a centroid entry is never served for incenter; the default rule's
    keys are what they were before the rule existed (no cache entry of the paper's protocol is recomputed)."""
    scene, incenter = small_tank, small_tank.with_rules("incenter")
    np.testing.assert_array_equal(scene.centers, scene.vertices[scene.faces].mean(axis=1))
    np.testing.assert_array_equal(incenter.centers, facet_centers(scene.vertices, scene.faces, "incenter"))
    assert np.abs(incenter.centers - scene.centers).max() > 0.05  # the tank's triangles are not equilateral
    assert scene.key == content_hash(scene.vertices, scene.faces, scene.mapped)
    assert scene.geometry_key == content_hash(scene.vertices, scene.faces)
    assert incenter.key != scene.key and incenter.geometry_key != scene.geometry_key
    # the centroid distance joins centroids whatever the centre rule: one entry for both
    assert geodesic.geodesic_key(incenter, "exact") == geodesic.geodesic_key(scene, "exact") == content_hash(
        scene.geometry_key, geodesic.ALGORITHM)
    with pytest.raises(SceneError, match=r"^scene.facet_center='incentre', expected one of centroid, incenter$"):
        scene.with_rules("incentre")
    with pytest.raises(SceneError, match=r"^geodesic.facet_distance='paths', expected one of centroid, vertex_"):
        scene.with_rules(facet_distance="paths")


def test_the_trial_builds_its_scene_with_both_rules():
    """``scene.facet_center`` and ``geodesic.facet_distance`` reach the scene a trial builds (ipp.config.build_scene,
    also the pre-flight's), not the scene function; ``protocol=authors`` sets both to the authors' rule."""
    from hydra import compose, initialize_config_module

    from ipp.config import build_scene

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        paper = compose(config_name="config", overrides=["scene.facets=200"])
        authors = compose(config_name="config", overrides=["scene.facets=200", "protocol=authors"])
    built = build_scene(paper)
    assert (built.facet_center, built.facet_distance) == ("centroid", "centroid")
    scene = build_scene(authors)
    assert (scene.facet_center, scene.facet_distance) == ("incenter", "vertex_paths")
    np.testing.assert_array_equal(scene.centers, facet_centers(built.vertices, built.faces, "incenter"))


# -- row 3: geodesic.facet_distance=centroid|vertex_paths ---------------------------------------------------------


def authors_rule(faces: np.ndarray, vertices: np.ndarray, centres: np.ndarray, g: np.ndarray) -> np.ndarray:
    """The authors' loops, naively: for i < j the vertex pair of least g(a, b) (``<=``: the last least pair in
    loop order), then g + ‖c_i − a‖ + ‖c_j − b‖, mirrored; 0 on the diagonal."""
    n = len(faces)
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            best, pick = 1e4, (0, 0)
            for a in faces[i]:
                for b in faces[j]:
                    if g[a, b] <= best:
                        best, pick = g[a, b], (a, b)
            out[i, j] = out[j, i] = (best + np.linalg.norm(centres[i] - vertices[pick[0]])
                                     + np.linalg.norm(centres[j] - vertices[pick[1]]))
    return out


def _grid(n: int = 4, size: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat n×n vertex grid on [0, size]², split into triangles along alternating diagonals."""
    xs = np.linspace(0.0, size, n)
    vertices = np.array([[x, y, 0.0] for y in xs for x in xs])
    faces = []
    for r in range(n - 1):
        for c in range(n - 1):
            a, b, d, e = r * n + c, r * n + c + 1, (r + 1) * n + c, (r + 1) * n + c + 1
            faces += [[a, b, e], [a, e, d]] if (r + c) % 2 else [[a, b, d], [b, e, d]]
    return vertices, np.array(faces)


@pytest.mark.parametrize("center", ["centroid", "incenter"])
def test_vertex_paths_on_a_flat_grid_is_the_authors_loops_with_euclidean_geodesics(center):
    """hai-zhu/mGP_planner 85f92c6, pre_processing/compute_face_geodesic_distance.m l. 24–49: for i < j the pair
    of vertices of least vertex geodesic (``if dis_ij <= dis_ij_min``, l. 36: ties to the last pair), then
    ``dis_ij_min + norm(F_center(i,:) - vertices(geo_idx_i,:)) + norm(F_center(j,:) - vertices(geo_idx_j,:))``
    (l. 44–46), mirrored (l. 47); vertex geodesics exact (pre_processing/compute_vertice_geodesic_distance.m l. 23,
    ``geodesic_new_algorithm(mesh, 'exact')``). On a
    flat convex grid the exact vertex geodesic is the straight segment, so the reference needs no geodesic
    solver: the loops above with g = Euclidean distance. Tolerance 1e-9 m (MMP's rounding)."""
    vertices, faces = _grid()
    scene = Scene("grid", vertices, faces, np.ones(len(faces), bool), np.array([[-1.0, -1, -1], [4, 4, 4]]),
                  watertight=False).with_rules(center, "vertex_paths")
    euclid = np.linalg.norm(vertices[:, None] - vertices[None], axis=2)
    expected = authors_rule(faces, vertices, scene.centers, euclid)
    got = geodesic._compute(scene, 1, "exact")["distances"]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # The pair is chosen by g alone, ties to the last (facets sharing an edge have two pairs at g = 0): not the
    # least total g + legs, which the wording suggests and which is shorter for some pairs here.
    legs = np.linalg.norm(scene.centers[:, None] - vertices[faces], axis=2)  # (F, 3)
    least_total = np.min(euclid[faces[:, None, :, None], faces[None, :, None, :]]
                         + legs[:, None, :, None] + legs[None, :, None, :], axis=(2, 3))
    np.fill_diagonal(least_total, 0.0)
    assert (least_total <= got + 1e-12).all() and (least_total < got - 1e-3).any()


def test_vertex_paths_on_a_closed_tank_is_the_authors_loops(small_tank):
    """The same loops on a small closed tank (200 facets, incenters as in the authors' code), with the vertex
    geodesics from MMP computed here vertex by vertex (compute_vertice_geodesic_distance.m: one exact propagation
    per source vertex): equal to rounding. Against the centroid rule the authors' distance is longer on average
    (the path detours through vertices) and differs by up to the legs' length."""
    scene = small_tank.with_rules("incenter", "vertex_paths")
    solver = pygeodesic.PyGeodesicAlgorithmExact(scene.vertices, scene.faces.astype(np.int32))
    targets = np.arange(len(scene.vertices), dtype=np.int32)
    g = np.array([solver.geodesicDistances(np.array([a], dtype=np.int32), targets)[0] for a in targets])
    expected = authors_rule(scene.faces, scene.vertices, scene.centers, g)
    got = geodesic._compute(scene, 1, "exact")["distances"]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    centroid = geodesic._compute(small_tank, 1, "exact")["distances"]
    assert (got - centroid).mean() > 0.1
    rows = geodesic.distances_from(scene, np.array([3, 50]))  # landmark rows: the rule from each source
    np.testing.assert_allclose(rows[0, 4:], got[3, 4:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[1, 51:], got[50, 51:], rtol=0, atol=1e-12)


def test_the_geodesic_cache_keys_on_the_distance_and_centre_rules(small_tank, tmp_path):
    """A cached centroid matrix is never served for vertex_paths, nor a vertex_paths one of incenters for
    centroids: four rules, three entries (the centroid distance is one entry for both centre rules)."""
    rules = [("centroid", "centroid"), ("incenter", "centroid"), ("centroid", "vertex_paths"),
             ("incenter", "vertex_paths")]
    matrices = {rule: geodesic.facet_distances(small_tank.with_rules(*rule), cache=tmp_path, method="exact")
                for rule in rules}
    keys = {rule: geodesic.geodesic_key(small_tank.with_rules(*rule), "exact") for rule in rules}
    assert len(set(keys.values())) == 3 and keys[rules[0]] == keys[rules[1]]
    np.testing.assert_array_equal(matrices[rules[0]], matrices[rules[1]])
    assert not np.allclose(matrices[rules[0]], matrices[rules[2]])
    assert not np.allclose(matrices[rules[2]], matrices[rules[3]])
    for rule in rules[2:]:  # read back from the cache: the same matrix
        np.testing.assert_array_equal(
            geodesic.facet_distances(small_tank.with_rules(*rule), cache=tmp_path, method="exact"), matrices[rule])


# -- row 5: trajectory.end_constraints.* ------------------------------------------------------------------------
# The authors build every trajectory with plan_path_waypoints(waypoints(:, 1:3), max_vel, max_acc) (hai-zhu/
# mGP_planner 37d80f4, planning/compute_objective_inspect.m l. 21; positions only: no yaw in the times), from the
# polynomial_trajectories MATLAB library their repository does not include. A copy of that library in the reference
# index (its repository unnamed there) has plan_path_waypoints with N = 11 (12 coefficients) and start/end vertices
# from create_vertex_start_end.m: ``isFixed(1:5) = 1`` of the (N+1)/2 = 6 knot derivatives, i.e. orders 0-4 fixed
# and the 5th free. The 0.01 s floor of its time estimate is the reading (issue 27 row 5), not re-read here.

def reference_segment(distance: int, k: int, r: int, fixed_up_to: int) -> np.ndarray:
    """Monomial coefficients (k,) of the one-segment minimiser of ∫₀¹ (q⁽ʳ⁾)² du with q(0) = 0, q(1) = distance and
    q⁽ʲ⁾(0) = q⁽ʲ⁾(1) = 0 for j = 1…fixed_up_to: the KKT system on the monomials (the Gram matrix of the r-th
    derivatives, ∫ uⁱ⁻ʳ uʲ⁻ʳ du, in closed form), solved in exact rational arithmetic (independent of ipp; in
    floating point the monomial system loses ~1e-7)."""
    fall = [math.prod(range(i - r + 1, i + 1)) if i >= r else 0 for i in range(k)]
    gram = [[Fraction(2 * fall[i] * fall[j], i + j - 2 * r + 1) if fall[i] and fall[j] else Fraction(0)
             for j in range(k)] for i in range(k)]
    rows, rhs = [], []
    for end, value in ((0, 0), (1, distance)):
        for order in range(fixed_up_to + 1):
            rows.append([Fraction(math.prod(range(i - order + 1, i + 1)) * end ** (i - order)) if i >= order
                         else Fraction(0) for i in range(k)])
            rhs.append(Fraction(value if order == 0 else 0))
    n = k + len(rows)
    system = [gram[i] + [row[i] for row in rows] + [Fraction(0)] for i in range(k)]
    system += [row + [Fraction(0)] * len(rows) + [b] for row, b in zip(rows, rhs, strict=True)]
    for col in range(n):  # Gauss-Jordan
        pivot = next(i for i in range(col, n) if system[i][col] != 0)
        system[col], system[pivot] = system[pivot], system[col]
        system[col] = [x / system[col][col] for x in system[col]]
        for i in range(n):
            if i != col and system[i][col] != 0:
                system[i] = [x - system[i][col] * y for x, y in zip(system[i], system[col], strict=True)]
    return np.array([float(system[i][-1]) for i in range(k)])


@pytest.mark.parametrize(("rule", "fixed_up_to"), [("all", 5), ("up_to_snap", 4)])
@pytest.mark.parametrize("derivative", [2, 4])
def test_end_derivatives_fixed_up_to_snap_leave_the_fifth_free(rule, fixed_up_to, derivative):
    """``trajectory.end_constraints.fixed_derivatives``: one 12-coefficient segment over 2 m, against the exact
    KKT reference above (``all``: derivatives 1–5 zero at both ends; ``up_to_snap``: 1–4, the authors'): position
    and 5th derivative along the segment equal to 1e-9 relative (measured ~1e-12); the authors' 5th derivative at
    the ends is not 0 and their cost is lower (one more free variable per end)."""
    ends = EndConstraints(fixed_derivatives=rule)
    traj = Trajectory.through(np.array([[0.0, 0, 0, 0], [2.0, 0, 0, 0]]), coefficients=12, derivative=derivative,
                              enforce_limits=False, end_constraints=ends)
    (duration,) = traj.segment_times
    q = np.polynomial.Polynomial(reference_segment(2, 12, derivative, fixed_up_to))
    t = np.linspace(0.0, duration, 41)
    np.testing.assert_allclose(traj.evaluate(t)[:, 0], q(t / duration), rtol=0, atol=1e-9 * 2.0)
    fifth = q.deriv(5)(t / duration) / duration**5
    np.testing.assert_allclose(traj.evaluate(t, order=5)[:, 0], fifth, rtol=0, atol=1e-9 * np.abs(fifth).max())
    assert (abs(fifth[0]) > 1e-3) == (rule == "up_to_snap")
    default = Trajectory.through(traj.waypoints, coefficients=12, derivative=derivative, enforce_limits=False)
    assert (traj.cost().sum() < default.cost().sum() * (1 - 1e-6)) == (rule == "up_to_snap")


def test_up_to_snap_with_interior_knots_keeps_continuity_and_lowers_the_cost():
    """Four waypoints: the free end derivatives change only the ends' rows; derivatives 0–5 stay continuous at the
    interior knots (shared knot variables) and the minimum over a larger set is no higher."""
    waypoints = np.array([[0.0, 0, 0, 0], [2, 1, 0, 0.3], [3, 3, 1, 0.6], [5, 3, 2, 0.2]])
    ours = Trajectory.through(waypoints, derivative=2, enforce_limits=False)
    authors = Trajectory.through(waypoints, derivative=2, enforce_limits=False,
                                 end_constraints=EndConstraints("up_to_snap"))
    np.testing.assert_array_equal(ours.segment_times, authors.segment_times)  # the same times, only the ends differ
    for knot in (1, 2):
        t = authors.times[knot]
        for order in range(6):
            left, right = (authors.evaluate(t, order, segment=s) for s in (knot - 1, knot))
            np.testing.assert_allclose(left, right, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(authors.knot_derivatives[[0, -1], 1:5], 0.0)
    assert np.abs(authors.knot_derivatives[[0, -1], 5]).max() > 1e-3
    assert authors.cost().sum() < ours.cost().sum()


def test_without_the_yaw_rate_limit_a_turn_on_the_spot_takes_the_minimum_time():
    """``trajectory.end_constraints.yaw_rate_limit``: a quarter turn on the spot (hand case). Ours: at least
    (π/2) / (π/2 rad/s) = 1 s and stretched until the peak yaw rate is ≤ π/2 rad/s; the authors' (false): no yaw term,
    so the segment lasts exactly the minimum segment time and turns faster than the limit (mean rate (π/2) / 0.1 s).
    The greedy's travel time (World.travel_time) follows the same rule: 1 s vs 0 s."""
    from ipp.planners.base import World

    waypoints = np.array([[0.0, 0, 0, 0], [0.0, 0, 0, np.pi / 2]])
    limited = Trajectory.through(waypoints, derivative=2, enforce_limits=False)
    free = Trajectory.through(waypoints, derivative=2, enforce_limits=False,
                              end_constraints=EndConstraints(yaw_rate_limit=False))
    t = np.linspace(0.0, 1.0, 2001)
    assert limited.duration >= 1.0
    assert np.abs(limited.sample(t * limited.duration).yaw_rate).max() <= np.pi / 2 * (1 + 1e-3)
    assert free.duration == 0.1
    assert np.abs(free.sample(t * free.duration).yaw_rate).max() > np.pi / 2 / 0.1
    np.testing.assert_allclose(free.evaluate(np.array([0.0, 0.1]))[:, 3], [0.0, np.pi / 2], rtol=0, atol=1e-12)
    ends = np.array([[0.0, 0, 0, np.pi / 2]])
    assert World(None, None, None, None, None).travel_time(waypoints[0], ends)[0] == 1.0
    world = World(None, None, None, None, None, end_constraints=EndConstraints(yaw_rate_limit=False))
    assert world.travel_time(waypoints[0], ends)[0] == 0.0


@pytest.mark.parametrize(("minimum", "expected"), [(None, 0.1), (0.01, 0.01)])
def test_a_zero_length_segment_lasts_the_minimum_segment_time(minimum, expected):
    """``trajectory.end_constraints.min_segment_time``: a repeated waypoint (no move, no turn: the time rule gives 0)
    lasts exactly the minimum, 0.1 s ours, 0.01 s the authors' (hand case); alone (at rest at both ends) the UAV
    stays put through it, after a move it passes the repeated waypoint at both of the segment's ends."""
    ends = EndConstraints() if minimum is None else EndConstraints(min_segment_time=minimum)
    alone = Trajectory.through(np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]]), derivative=2, enforce_limits=False,
                               end_constraints=ends)
    assert alone.duration == expected
    np.testing.assert_allclose(alone.evaluate(np.linspace(0.0, expected, 11))[:, :3], [[1.0, 0, 0]] * 11, rtol=0,
                               atol=1e-12)
    waypoints = np.array([[0.0, 0, 0, 0], [1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    traj = Trajectory.through(waypoints, derivative=2, enforce_limits=False, end_constraints=ends)
    assert traj.segment_times[1] == expected
    np.testing.assert_allclose(traj.evaluate(traj.times[1:])[:, :3], waypoints[1:, :3], rtol=0, atol=1e-9)


def test_end_constraints_reject_bad_values_in_one_line():
    with pytest.raises(ValueError, match=r"^trajectory.end_constraints.fixed_derivatives='snap', expected one of all, "
                                         r"up_to_snap$"):
        EndConstraints("snap")
    with pytest.raises(ValueError, match=r"trajectory.end_constraints.min_segment_time"):
        EndConstraints(min_segment_time=-0.1)
    with pytest.raises(ValueError, match=r"^trajectory.end_constraints.yaw_rate_limit=1, expected true or false$"):
        EndConstraints(yaw_rate_limit=1)
