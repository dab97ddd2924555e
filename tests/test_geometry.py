"""Tests of the collision geometry (paper §IV-D.4): the ESDF against trimesh's exact signed distance, the
ground and flight-box obstacles, line of sight (scalar and vectorised), caching and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from ipp.geometry import (
    ESDF,
    UAV_RADIUS,
    check_waypoints,
    clearance,
    ground_height,
    line_of_sight,
    line_of_sight_many,
)
from ipp.scenes import _scene

VOXEL_DIAGONAL = 0.5 * math.sqrt(3)


@pytest.fixture(scope="module")
def esdf(tank):
    return ESDF.build(tank)


def test_esdf_matches_trimesh_signed_distance(tank, esdf):
    rng = np.random.default_rng(0)
    points = rng.uniform(tank.box[0], tank.box[1], size=(3000, 3))
    exact = -trimesh.proximity.signed_distance(tank.mesh, points)  # trimesh: positive INSIDE
    error = np.abs(esdf.mesh_distance(points) - exact)
    near = np.abs(exact) <= 1.0
    print(f"ESDF error: mean {error.mean():.4f} m, max {error.max():.4f} m; within 1 m of the surface: "
          f"mean {error[near].mean():.4f} m, max {error[near].max():.4f} m ({near.sum()} points)")
    assert error.max() <= VOXEL_DIAGONAL
    # The exact near-surface band and the closest-point propagation do much better than one voxel.
    assert error.max() <= 0.15
    assert error[near].max() <= 0.12
    assert error.mean() <= 0.03


def test_inside_is_negative_outside_positive(tank, esdf):
    rng = np.random.default_rng(1)
    radius = rng.uniform(0, 5.4, 200)
    angle = rng.uniform(0, 2 * np.pi, 200)
    inside = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(2.5, 19.5, 200)])
    assert (esdf.mesh_distance(inside) < 0).all()
    assert (esdf(inside) < 0).all()
    outside = inside.copy()
    outside[:, :2] *= 8.0 / np.maximum(radius, 1e-3)[:, None]  # the same directions, 2 m beyond the wall
    assert np.allclose(esdf.mesh_distance(outside), 2.0, atol=0.05)


def test_ground_term(small_tank, tmp_path):
    # A box whose floor is below the ground, so that the ground plane is the nearest obstacle.
    scene = _scene("low-box", small_tank.mesh, small_tank.mapped, [[-14, -14, -1], [14, 14, 30]])
    field = ESDF.build(scene, directory=tmp_path)
    assert field.ground == 0.0
    value = field([12.0, 12.0, 0.3])[0]
    assert value == pytest.approx(0.3, abs=1e-9)  # the ground is analytic: exact, well within a voxel
    assert field([12.0, 12.0, -0.2])[0] == pytest.approx(-0.2, abs=1e-9)  # below the ground: collision


def test_ground_height_rule(small_tank):
    lifted = small_tank.mesh.copy()
    lifted.apply_translation([0, 0, 1.5])  # like the airliner: the lowest point above the ground z = 0
    sunk = small_tank.mesh.copy()
    sunk.apply_translation([0, 0, -5.0])
    box = [[-14, -14, 2], [14, 14, 30]]
    assert ground_height(small_tank) == 0.0
    assert ground_height(_scene("lifted", lifted, small_tank.mapped, box)) == 0.0
    assert ground_height(_scene("sunk", sunk, small_tank.mapped, box)) == pytest.approx(-5.0)


def test_box_faces_are_obstacles(tank, esdf):
    # 0.3 m above the box floor (z = 2) and far from the tank: the floor is the nearest obstacle.
    assert esdf([12.0, 12.0, 2.3])[0] == pytest.approx(0.3, abs=1e-9)
    assert esdf([0.0, 13.5, 12.0])[0] == pytest.approx(0.5, abs=1e-9)
    outside = np.array([[0, 0, 31], [15, 0, 10], [0, -14.5, 10], [10, 10, 1.9], [100, 100, 100], [-50, 3, -7]])
    assert (esdf(outside) < 0).all()
    assert esdf.clearance(outside) < 0


def test_clearance_of_samples(esdf):
    rng = np.random.default_rng(2)
    points = rng.uniform([-14, -14, 2], [14, 14, 30], size=(500, 3))
    assert clearance(esdf, points) == esdf(points).min()
    assert clearance(esdf, np.empty((0, 3))) == math.inf
    assert esdf([0.0, -10.0, 10.0]).shape == (1,)


def test_line_of_sight_through_and_around(esdf):
    assert not line_of_sight(esdf, [-10, 0, 10], [10, 0, 10])  # straight through the tank
    assert line_of_sight(esdf, [-10, 0, 10], [0, -10, 10])  # a chord 1.07 m from the wall
    assert line_of_sight(esdf, [-10, 0, 26], [10, 0, 26])  # over the dome
    assert not line_of_sight(esdf, [-10, 0, 10], [-10, 0, 35])  # leaves the box
    # The chord passes 1.07 m from the wall: blocked once the radius exceeds that.
    assert not line_of_sight(esdf, [-10, 0, 10], [0, -10, 10], radius=1.2)
    assert line_of_sight(esdf, [-10, 0, 10], [-10, 0, 10])  # zero length: the point itself


def test_line_of_sight_many_equals_scalar(esdf):
    rng = np.random.default_rng(3)
    start = np.array([-7.07, -7.07, 4.0])
    ends = rng.uniform([-13, -13, 3], [13, 13, 29], size=(200, 3))
    many = line_of_sight_many(esdf, start, ends)
    scalar = np.array([line_of_sight(esdf, start, end) for end in ends])
    assert many.dtype == bool and many.shape == (200,)
    np.testing.assert_array_equal(many, scalar)
    assert 0 < many.sum() < 200  # both outcomes occur
    np.testing.assert_array_equal(line_of_sight_many(esdf, start, ends, radius=2.0, step=0.1),
                                  [line_of_sight(esdf, start, e, radius=2.0, step=0.1) for e in ends])
    assert line_of_sight_many(esdf, start, np.empty((0, 3))).shape == (0,)
    np.testing.assert_array_equal(line_of_sight_many(esdf, start, ends[:50], radius=UAV_RADIUS),
                                  [line_of_sight(esdf, start, e, radius=UAV_RADIUS) for e in ends[:50]])


def test_open_mesh_is_unsigned(small_tank, tmp_path):
    mesh = small_tank.mesh.copy()
    keep = mesh.triangles_center[:, 2] < 19.0  # drop the dome: an open cup
    mesh.update_faces(keep)
    mesh.remove_unreferenced_vertices()
    scene = _scene("cup", mesh, small_tank.mapped[keep], small_tank.box)
    assert not scene.watertight
    field = ESDF.build(scene, directory=tmp_path)
    assert not field.signed
    assert (field.values >= 0).all()  # everything counts as outside
    points = np.random.default_rng(4).uniform(scene.box[0], scene.box[1], size=(500, 3))
    exact = scene.mesh.nearest.on_surface(points)[1]
    assert np.abs(field.mesh_distance(points) - exact).max() <= VOXEL_DIAGONAL


def test_cache_and_key(small_tank, tmp_path, monkeypatch):
    import ipp.geometry as geometry

    first = ESDF.build(small_tank, directory=tmp_path)

    def recompute(*args, **kwargs):
        raise AssertionError("the ESDF was recomputed instead of read from the cache")

    with monkeypatch.context() as patch:  # a cache hit (cold / cached times: `python -m ipp.bench`)
        patch.setattr(geometry, "_mesh_sdf", recompute)
        second = ESDF.build(small_tank, directory=tmp_path)
        # the field depends on the geometry and the box, not on which facets are mapped
        unmapped = _scene("tank", small_tank.mesh, np.zeros(small_tank.n_facets, bool), small_tank.box)
        third = ESDF.build(unmapped, directory=tmp_path)
    np.testing.assert_array_equal(first.values, second.values)
    np.testing.assert_array_equal(first.values, third.values)
    assert first.key == second.key == third.key
    coarse = ESDF.build(small_tank, resolution=1.0, directory=tmp_path)
    assert coarse.key != first.key
    assert coarse.values.shape[0] < first.values.shape[0]


@pytest.mark.parametrize("resolution", [0, -0.5, float("nan"), float("inf"), "half"])
def test_bad_resolution(small_tank, resolution):
    with pytest.raises(ValueError, match="resolution=.*expected a positive"):
        ESDF.build(small_tank, resolution=resolution)


def test_bad_inputs(small_tank, esdf):
    with pytest.raises(ValueError, match="expected at most"):
        ESDF.build(small_tank, resolution=0.01)
    inverted = _scene("inverted", small_tank.mesh, small_tank.mapped, [[14, -14, 2], [-14, 14, 30]])
    with pytest.raises(ValueError, match="box=.*min < max"):
        ESDF.build(inverted)
    with pytest.raises(ValueError, match="ground=nan, expected a finite height in m"):
        ESDF.build(small_tank, ground=float("nan"))
    with pytest.raises(ValueError, match=r"points\.shape=\(4, 2\), expected \(K, 3\) or \(3,\) positions"):
        esdf(np.zeros((4, 2)))
    with pytest.raises(ValueError, match=r"points=\[0\.0, nan, 3\.0\], expected finite positions"):
        esdf([0.0, np.nan, 3.0])
    with pytest.raises(ValueError, match="line_of_sight: step=0, expected a positive finite number in m"):
        line_of_sight(esdf, [0, -10, 10], [0, 10, 10], step=0)
    with pytest.raises(ValueError, match="line_of_sight: radius=-1, expected a non-negative finite number in m"):
        line_of_sight_many(esdf, [0, -10, 10], [[0, 10, 10]], radius=-1)
    with pytest.raises(ValueError, match=r"ends\.shape=\(3, 4\), expected \(K, 3\)"):
        line_of_sight_many(esdf, [0, -10, 10], np.zeros((3, 4)))


def test_check_waypoints_accepts_free_waypoints(tank, esdf):
    check_waypoints(esdf, [[-10.0, 0.0, 10.0]])
    check_waypoints(esdf, [[-10.0, 0.0, 10.0, 0.5], [10.0, 0.0, 20.0, -1.0]])  # (N, 4) with yaw
    check_waypoints(esdf, np.zeros((0, 3)))
    check_waypoints(esdf, tank.box)  # the box's corners are inside it


def test_check_waypoints_inside_the_structure(tank, esdf):
    with pytest.raises(ValueError, match=r"^waypoints\[1\]=\(0\.00, 0\.00, 10\.00\) is inside the structure "
                                         r"\(clearance -\d\.\d\d m\), expected a clearance >= 0\.60 m$") as error:
        check_waypoints(esdf, [[-10.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
    clearance_found = float(str(error.value).split("clearance ")[1].split(" m")[0])
    assert clearance_found == pytest.approx(-6.0, abs=0.1)  # 6 m inside the 6 m-radius wall
    with pytest.raises(ValueError, match=r"^waypoints\[0\]=\(-6\.30, 0\.00, 10\.00\) is too close to the "
                                         r"structure \(clearance 0\.3\d m\), expected a clearance >= 0\.60 m$"):
        check_waypoints(esdf, [[-6.3, 0.0, 10.0, 0.0]], radius=UAV_RADIUS)
    check_waypoints(esdf, [[-6.3, 0.0, 10.0]], radius=0.2)


def test_check_waypoints_outside_the_box(esdf):
    with pytest.raises(ValueError, match=r"^waypoints\[1\]=\(30\.00, 0\.00, 10\.00\) is outside the flight box, "
                                         r"expected a position within \[\[-14\.00, -14\.00, 2\.00\], "
                                         r"\[14\.00, 14\.00, 30\.00\]\]$"):
        check_waypoints(esdf, [[-10.0, 0.0, 10.0], [30.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
    with pytest.raises(ValueError, match=r"^waypoints\[0\]=\(-10\.00, 0\.00, 1\.99\) is outside"):
        check_waypoints(esdf, [[-10.0, 0.0, 1.994]])  # just below the floor, rounded to 0.01 m


def test_check_waypoints_bad_input(esdf):
    with pytest.raises(ValueError, match=r"^waypoints\.shape=\(2, 2\), expected \(K, 3\), \(K, 4\), \(3,\) or \(4,\)"):
        check_waypoints(esdf, np.zeros((2, 2)))
    with pytest.raises(ValueError, match=r"^waypoints\[0\]=\[-10\.0, nan, 10\.0\], expected finite waypoints"):
        check_waypoints(esdf, [[-10.0, np.nan, 10.0]])
    with pytest.raises(ValueError, match=r"^check_waypoints: radius=-1\.0, "
                                         r"expected a non-negative finite number in m$"):
        check_waypoints(esdf, [[-10.0, 0.0, 10.0]], radius=-1.0)


def test_line_of_sight_holds_between_its_samples(esdf):
    """A segment that passes the line-of-sight check keeps the radius everywhere along it, not only at its
    samples half a voxel apart: brute force at 5 mm on 20,000 random segments about the tank, of which one
    dipped to 0.5998 m between the samples of the check before it took a second look near the radius. (The
    planners' straight rest-to-rest replacement relies on it: it must then pass the flight check.)"""
    rng = np.random.default_rng(7)
    starts = rng.uniform([-13, -13, 3], [13, 13, 29], size=(20_000, 3))
    ends = starts + rng.normal(size=(20_000, 3)) * 6.0
    passed = np.array([line_of_sight(esdf, a, b) for a, b in zip(starts, ends, strict=True)])
    assert passed.sum() > 7000
    assert min(_brute_force_minima(esdf, starts[passed], ends[passed], spacing=0.005)) >= UAV_RADIUS


def _brute_force_minima(esdf, starts: np.ndarray, ends: np.ndarray, spacing: float) -> np.ndarray:
    """(K,) smallest ESDF value along each segment starts[k] → ends[k] (K, 3), by plain evaluation of samples at
    most ``spacing`` apart along that segment (its own length sets its count)."""
    minima = []
    for a, b in zip(starts, ends, strict=True):
        t = np.linspace(0.0, 1.0, int(np.linalg.norm(b - a) / spacing) + 2)
        minima.append(esdf(a + t[:, None] * (b - a)).min())
    return np.array(minima)
