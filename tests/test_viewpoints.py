"""Tests of the viewpoint library and best yaw (paper §IV-D.2, §IV-E.1): collision-free poses that see mapped
facets, yaws equal to a naive per-yaw argmax, the tank library against the authors' lattice, caching and
bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipp.geometry import ESDF, UAV_RADIUS
from ipp.sensors import Camera
from ipp.viewpoints import (
    BAND,
    MARGIN,
    SPACING,
    Library,
    best_yaw,
    build_library,
    shell_positions,
    tank_lattice,
    yaw_grid,
)


@pytest.fixture(scope="module")
def esdf(tank):
    return ESDF.build(tank)


@pytest.fixture(scope="module")
def library(tank, esdf) -> Library:
    return build_library(tank, esdf=esdf)


def naive_best(camera, scene, position, n_yaws):
    """(best yaw, its mapped count, all counts): one Camera.visible call per yaw of the grid."""
    counts = [int(scene.mapped[camera.visible(scene, [*position, yaw])].sum()) for yaw in yaw_grid(n_yaws)]
    return yaw_grid(n_yaws)[int(np.argmax(counts))], max(counts), counts


def test_poses_are_collision_free_and_see_mapped_facets(tank, esdf, library):
    assert library.poses.shape == (len(library), 4)
    assert (esdf(library.positions) >= UAV_RADIUS + MARGIN - 1e-9).all()
    assert (library.seen >= 1).all()
    recount = [int(tank.mapped[facets].sum()) for facets in library.views.split()]
    np.testing.assert_array_equal(library.seen, recount)
    # The stored visibility is exactly the camera's for those poses.
    direct = Camera().views(tank, library.poses)
    np.testing.assert_array_equal(library.views.indptr, direct.indptr)
    np.testing.assert_array_equal(library.views.facets, direct.facets)
    np.testing.assert_array_equal(library.views.distances, direct.distances)


def test_yaw_is_the_argmax_over_the_grid(tank, library):
    camera = Camera()
    for index in np.random.default_rng(0).choice(len(library), size=4, replace=False):
        yaw, seen, counts = naive_best(camera, tank, library.positions[index], 36)
        assert library.yaws[index] == pytest.approx(yaw)
        assert library.seen[index] == seen
    # A coarser grid through best_yaw directly, from a position off the library.
    position = np.array([-9.0, 3.0, 15.0])
    yaw, _, _ = naive_best(camera, tank, position, 12)
    assert best_yaw(tank, camera, position, n_yaws=12)[0] == pytest.approx(yaw)


def test_best_yaw_matches_library(tank, library):
    """The batched search of all positions at once equals the library's and a search of a subset (its
    speed is printed by ``python -m ipp.bench``)."""
    camera = Camera()
    np.testing.assert_allclose(best_yaw(tank, camera, library.positions), library.yaws)
    yaws = best_yaw(tank, camera, library.positions[:10])
    np.testing.assert_array_equal(yaws, library.yaws[:10])
    assert best_yaw(tank, camera, np.empty((0, 3))).shape == (0,)
    # Inside the tank nothing is seen: the first yaw of the grid.
    assert best_yaw(tank, camera, [0.0, 0.0, 10.0])[0] == -math.pi


def test_tank_library_resembles_the_authors(tank, esdf, library):
    positions = library.positions
    print(f"tank library: {len(library)} poses, heights {positions[:, 2].min():.1f}..{positions[:, 2].max():.1f} m, "
          f"mapped facets seen per pose {library.seen.min()}..{library.seen.max()}")
    assert 30 <= len(library) <= 100
    to_mesh = esdf.mesh_distance(positions)
    assert ((to_mesh >= 2.0) & (to_mesh <= 8.0)).all()  # the camera's range
    assert ((to_mesh >= BAND[0] - 0.05) & (to_mesh <= BAND[1] + 0.05)).all()
    assert positions[:, 2].min() <= 4.0 and positions[:, 2].max() >= 24.0
    # All around the tank: every 45° sector holds poses on the side (below the dome).
    side = positions[positions[:, 2] < 20.0]
    sectors = np.floor(np.arctan2(side[:, 1], side[:, 0]) / (np.pi / 4)).astype(int) % 8
    assert set(sectors) == set(range(8))
    # Poisson-disk spacing.
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=2) + np.eye(len(positions)) * 1e9
    assert gaps.min() >= SPACING * (1 - 1e-6)


def test_tank_lattice_is_the_authors(tank, esdf):
    lattice = tank_lattice()
    assert lattice.shape == (48, 3)
    np.testing.assert_allclose(np.hypot(lattice[:, 0], lattice[:, 1]), 10.0)
    np.testing.assert_allclose(np.unique(lattice[:, 2]), [4, 8, 12, 16, 20, 24])
    assert np.isclose(lattice, [-7.0710678, -7.0710678, 4.0]).all(axis=1).any()  # the paper's start
    library = build_library(tank, esdf=esdf, positions=lattice)
    assert len(library) == 48  # all free and seeing the wall
    np.testing.assert_array_equal(library.source, np.arange(48))


def test_shell_is_deterministic_and_drops_blocked_candidates(tank, esdf):
    np.testing.assert_array_equal(shell_positions(esdf), shell_positions(esdf))
    # Candidates inside the tank, outside the box and too close to the wall are dropped, the rest kept.
    candidates = np.array([[0, 0, 10], [-10, 0, 10], [0, 0, 40], [6.3, 0, 10], [0, -10, 18]])
    library = build_library(tank, esdf=esdf, positions=candidates)
    np.testing.assert_array_equal(library.source, [1, 4])


def test_cached_build_equals_first_and_is_read_not_recomputed(small_tank, tmp_path, monkeypatch):
    import ipp.viewpoints as viewpoints

    first = build_library(small_tank, directory=tmp_path)  # also builds the ESDF

    def recompute(*args, **kwargs):
        raise AssertionError("the library was recomputed instead of read from the cache")

    with monkeypatch.context() as patch:  # a cache hit (cold / cached times: `python -m ipp.bench`)
        patch.setattr(viewpoints, "_library_arrays", recompute)
        second = build_library(small_tank, directory=tmp_path)
    for name in ("poses", "seen", "source"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    for name in ("indptr", "facets", "distances"):
        np.testing.assert_array_equal(getattr(first.views, name), getattr(second.views, name))
    # Another camera is another entry, not a stale hit.
    narrow = build_library(small_tank, camera=Camera(max_range=6.0), directory=tmp_path)
    assert narrow.views.distances.max() <= 6.0 < first.views.distances.max()


@pytest.mark.parametrize(("settings", "message"), [
    ({"spacing": 0}, "spacing=0, expected a positive"),
    ({"spacing": float("nan")}, "spacing=nan"),
    ({"band": (5.0, 3.0)}, r"band=\(5.0, 3.0\), expected"),
    ({"band": (-1.0, 3.0)}, "band="),
    ({"band": 4.0}, "band=4.0"),
    ({"n_yaws": 0}, "n_yaws=0, expected a positive integer"),
    ({"n_yaws": 2.5}, "n_yaws=2.5, expected a positive integer"),
    ({"radius": -0.6}, "radius=-0.6, expected a non-negative"),
    ({"margin": "a lot"}, "margin='a lot', expected a non-negative finite number in m"),
    ({"positions": np.zeros((3, 2))}, r"positions\.shape=\(3, 2\), expected \(K, 3\) or \(3,\) positions"),
])
def test_bad_settings(tank, esdf, settings, message):
    with pytest.raises(ValueError, match=message):
        build_library(tank, esdf=esdf, **settings)


def test_bad_inputs_elsewhere(tank):
    with pytest.raises(ValueError, match=r"positions\[0\]=\[0\.0, nan, 3\.0\], expected finite positions"):
        best_yaw(tank, Camera(), [[0.0, np.nan, 3.0]])
    with pytest.raises(ValueError, match="n_yaws=-3, expected a positive integer"):
        yaw_grid(-3)
    with pytest.raises(ValueError, match="tank_lattice: radius=0, expected a positive finite number in m"):
        tank_lattice(radius=0)
    with pytest.raises(ValueError, match="heights="):
        tank_lattice(heights=[])


def test_yaw_table_holds_the_best_yaw_at_its_nodes(small_tank, tmp_path):
    from ipp.geometry import ESDF
    from ipp.sensors import Camera
    from ipp.viewpoints import best_yaw, build_yaw_table

    camera = Camera()
    esdf = ESDF.build(small_tank, directory=tmp_path)
    table = build_yaw_table(small_tank, camera, esdf, spacing=2.0, directory=tmp_path)
    rng = np.random.default_rng(0)
    index = np.column_stack([rng.integers(0, n, 40) for n in table.yaws.shape])
    nodes = table.origin + 2.0 * index
    near = np.abs(esdf.mesh_distance(nodes)) <= camera.max_range
    assert near.sum() >= 10
    np.testing.assert_array_equal(table(nodes[near]), best_yaw(small_tank, camera, nodes[near]))
    np.testing.assert_array_equal(table(nodes[~near]), -np.pi)
    # Off-node positions take the nearest node's yaw; the second build comes from the cache, identical.
    np.testing.assert_array_equal(table(nodes + 0.9), table(nodes))
    again = build_yaw_table(small_tank, camera, esdf, spacing=2.0, directory=tmp_path)
    np.testing.assert_array_equal(again.yaws, table.yaws)


# -- the authors' ring lattices as a library (library=lattice, planner.viewpoints=ring) ----------------------

def test_lattice_library_is_the_authors_48_pose_ring_facing_the_axis(tank, esdf):
    from ipp.viewpoints import lattice_library

    camera = Camera()
    library = lattice_library(tank, camera, "lattice", esdf)
    assert len(library) == 48
    np.testing.assert_array_equal(library.source, np.arange(48))
    np.testing.assert_allclose(library.positions, tank_lattice(), atol=1e-12)  # r 10 m, 8 azimuths, 4:4:24 m
    # Yaw faces the axis: body forward (cos ψ, sin ψ) is the unit vector from the pose to (0, 0).
    inward = -library.positions[:, :2] / np.linalg.norm(library.positions[:, :2], axis=1, keepdims=True)
    np.testing.assert_allclose(np.column_stack([np.cos(library.yaws), np.sin(library.yaws)]), inward, atol=1e-12)
    assert np.isclose(library.poses, [-7.0710678, -7.0710678, 4.0, np.pi / 4]).all(axis=1).any()  # the start
    views = camera.views(tank, library.poses)
    for name in ("indptr", "facets", "distances"):
        np.testing.assert_array_equal(getattr(library.views, name), getattr(views, name))
    naive_seen = [int(tank.mapped[camera.visible(tank, pose)].sum()) for pose in library.poses]
    np.testing.assert_array_equal(library.seen, naive_seen)


def test_coverage_ring_is_32_poses_at_the_sweep_heights(tank, esdf):
    from ipp.viewpoints import lattice_library

    ring = lattice_library(tank, Camera(), "coverage_lattice", esdf)
    assert len(ring) == 32
    np.testing.assert_allclose(np.unique(ring.positions[:, 2]), [6, 12, 18, 24], atol=1e-12)
    np.testing.assert_allclose(np.hypot(ring.positions[:, 0], ring.positions[:, 1]), 10.0, atol=1e-12)


def test_lattice_poses_face_an_off_centre_axis():
    from ipp.viewpoints import lattice_poses

    poses = lattice_poses({"center": (3.0, -2.0), "radius": 4.0, "n_azimuths": 5, "heights": (1.0, 2.0)})
    assert poses.shape == (10, 4)
    ahead = poses[:, :2] + 4.0 * np.column_stack([np.cos(poses[:, 3]), np.sin(poses[:, 3])])
    np.testing.assert_allclose(ahead, np.tile([3.0, -2.0], (10, 1)), atol=1e-12)  # 4 m ahead is the axis
    np.testing.assert_allclose(poses[:, 2], np.repeat([1.0, 2.0], 5))  # height-major


def test_lattice_library_drops_blind_poses_loudly_and_rejects_blocked_ones(tank, esdf):
    from dataclasses import replace

    from ipp.viewpoints import lattice_library

    high = replace(tank, info={**tank.info, "lattice": {"center": (0.0, 0.0), "radius": 10.0, "n_azimuths": 8,
                                                        "heights": (4.0, 28.5)}})  # 7 m over the dome: blind
    with pytest.warns(UserWarning, match="8 of 16 poses of scene 'cylinder''s lattice see no mapped facet"):
        library = lattice_library(high, Camera(), "lattice", esdf)
    np.testing.assert_array_equal(library.source, np.arange(8))
    close = replace(tank, info={**tank.info, "lattice": {"center": (0.0, 0.0), "radius": 6.3, "n_azimuths": 8,
                                                         "heights": (10.0,)}})
    with pytest.raises(ValueError, match=r"^lattice_library: 8 of 8 poses of scene 'cylinder''s lattice have "
                                         r"clearance below 1 m, e.g. \[6.3, 0.0, 10.0\]"):
        lattice_library(close, Camera(), "lattice", esdf)


def test_lattice_library_names_a_missing_lattice(tank, esdf):
    from dataclasses import replace

    from ipp.viewpoints import lattice_library

    with pytest.raises(ValueError, match=r"^lattice_library: scene 'bare' has no ring lattice info\['lattice'\], "
                                         r"expected a scene with one \(scene=file: set scene.lattice="):
        lattice_library(replace(tank, name="bare", info={}), Camera(), "lattice", esdf)
    with pytest.raises(ValueError, match=r"^lattice_library: which='ring', expected one of lattice, coverage_lattice"):
        lattice_library(tank, Camera(), "ring", esdf)
