"""Issue 14 (everything but the map): heat-method geodesics against closed forms and exact MMP, the scenes'
limits, and a 100k-facet mesh through every scene precomputation (slow test: ``-m slow``)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import trimesh

import ipp.geodesic as geodesic
from ipp.bench.heat_errors import cylinder_side_pairs
from ipp.records import read_metadata
from ipp.scenes import _scene, cylinder_tank

BOX = [[-20, -20, -20], [20, 20, 20]]


@pytest.fixture(scope="module")
def small_tank():
    """A 300-facet tank (the tolerances below were measured on it; conftest's small_tank has 400)."""
    return cylinder_tank(facets=300)


def _side_sources(scene, count: int, seed: int = 1) -> np.ndarray:
    z = scene.centers[:, 2]
    side = np.flatnonzero((np.abs(scene.normals[:, 2]) < 0.2) & (z > 0) & (z < scene.info["height"]))
    return np.random.default_rng(seed).choice(side, count, replace=False)


def _relative(approx: np.ndarray, reference: np.ndarray) -> np.ndarray:
    keep = reference > 0
    return np.abs(approx[keep] - reference[keep]) / reference[keep]


# ---------------------------------------------------------------------------------------------------
# Heat method: closed form, exact MMP
# ---------------------------------------------------------------------------------------------------

def test_heat_method_on_the_cylinder_is_within_its_bound_and_improves_with_refinement(tank, small_tank):
    """The smooth cylinder's geodesic between side points is the unrolled segment hypot(r·Δθ, Δz) (where no
    path over a rim is shorter; tests/test_geodesic.py derives the bound). Measured: mean relative error
    0.86 % (max 16.5 %, at neighbouring facets; 5.0 % beyond 3 m) on the 2224-facet tank, 2.3 % mean on the
    300-facet one. Bounds: 1.2 % mean, 20 % max, 6 % max beyond 3 m, and the finer mesh at least twice as
    accurate (the heat method's error shrinks with the edge length)."""
    means = {}
    for scene in (tank, small_tank):
        sources = _side_sources(scene, 40)
        heat = geodesic.distances_from(scene, sources, method="heat")
        side, unrolled = cylinder_side_pairs(scene, sources)
        keep = np.isfinite(unrolled) & (unrolled > 0)
        error = np.abs(heat[:, side][keep] - unrolled[keep]) / unrolled[keep]
        means[scene.n_facets] = error.mean()
        if scene is tank:
            far = unrolled[keep] > 3.0
            print(f"heat vs cylinder: {keep.sum()} pairs, mean {error.mean():.3%}, max {error.max():.3%}, "
                  f"max beyond 3 m {error[far].max():.3%}")
            assert keep.sum() > 20_000
            assert error.mean() <= 0.012 and error.max() <= 0.20 and error[far].max() <= 0.06
    assert means[tank.n_facets] * 2 <= means[small_tank.n_facets]


def test_heat_rows_against_exact_mmp_on_a_small_mesh(small_tank):
    """Same sources and targets (the centroid-refined mesh of both methods): mean relative error 2.5 %,
    99th percentile 9.6 % measured on the 300-facet tank; bounds 3.5 % and 12 %. Row i starts at 0."""
    sources = np.arange(0, small_tank.n_facets, 10)
    heat = geodesic.distances_from(small_tank, sources, method="heat")
    exact = geodesic.distances_from(small_tank, sources, method="exact")
    error = _relative(heat, exact)
    print(f"heat vs MMP, 300 facets: mean {error.mean():.3%}, p99 {np.quantile(error, 0.99):.3%}")
    assert error.mean() <= 0.035 and np.quantile(error, 0.99) <= 0.12
    assert np.all(heat[np.arange(len(sources)), sources] == 0.0) and np.all(heat >= 0.0)


def test_heat_matrix_is_symmetric_cached_under_its_own_key_and_float32_on_disk(small_tank, tmp_path, monkeypatch):
    heat = geodesic.facet_distances(small_tank, cache=tmp_path, method="heat")
    assert heat.dtype == np.float64 and np.array_equal(heat, heat.T) and np.all(np.diag(heat) == 0.0)
    assert geodesic.geodesic_key(small_tank, "heat") != geodesic.geodesic_key(small_tank, "exact")
    assert geodesic.geodesic_key(small_tank, "auto") == geodesic.geodesic_key(small_tank, "exact")  # 300 <= 4000
    assert [path.stem for path in (tmp_path / "geodesic").glob("*.npz")] == [geodesic.geodesic_key(small_tank, "heat")]
    with np.load(tmp_path / "geodesic" / f"{geodesic.geodesic_key(small_tank, 'heat')}.npz") as data:
        assert data["distances"].dtype == np.float32
        np.testing.assert_array_equal(data["distances"].astype(np.float64), heat)

    def fail(*_arguments, **_keywords):
        raise AssertionError("recomputed although cached")

    monkeypatch.setattr(geodesic, "_compute", fail)
    np.testing.assert_array_equal(geodesic.facet_distances(small_tank, cache=tmp_path, method="heat"), heat)


def test_heat_on_a_flat_plate_and_across_components(tmp_path):
    """On a flat square the geodesic is the straight segment; two separate plates are infinitely far apart
    (the heat method runs per connected component, as MMP does)."""
    from tests.test_geodesic import plate

    first, second = plate(cells=6, seed=1), plate(cells=4, offset=(10.0, 0.0, 1.0), seed=2)
    both = _scene("two plates", trimesh.util.concatenate([first, second]), np.ones(72 + 32, dtype=bool), BOX)
    distances = geodesic.facet_distances(both, cache=tmp_path, method="heat")
    n = len(first.faces)
    assert np.isinf(distances[:n, n:]).all() and np.isfinite(distances[:n, :n]).all()
    centres = both.centers[:n]
    euclidean = np.linalg.norm(centres[:, None] - centres[None], axis=-1)
    error = _relative(distances[:n, :n], euclidean)
    print(f"heat on a plate: mean {error.mean():.3%}, max {error.max():.3%}")
    assert error.mean() <= 0.05


def test_heat_rows_from_worker_processes_equal_one_process(small_tank):
    sources = np.arange(0, small_tank.n_facets, 30)
    np.testing.assert_array_equal(geodesic.distances_from(small_tank, sources, n_jobs=2, method="heat"),
                                  geodesic.distances_from(small_tank, sources, method="heat"))


def test_geodesic_methods_and_limits_fail_in_one_line(small_tank, tmp_path, monkeypatch):
    assert geodesic.resolve_method("auto", geodesic.AUTO_EXACT_MAX_FACETS) == "exact"
    assert geodesic.resolve_method("auto", geodesic.AUTO_EXACT_MAX_FACETS + 1) == "heat"
    with pytest.raises(ValueError, match=r"geodesic.method='fast', expected one of exact, heat, auto"):
        geodesic.facet_distances(small_tank, cache=tmp_path, method="fast")
    n = small_tank.n_facets
    with pytest.raises(ValueError, match=rf"source facet {n}, expected 0..{n - 1}"):
        geodesic.distances_from(small_tank, [0, n], method="heat")
    monkeypatch.setattr(geodesic, "MATRIX_MAX_FACETS", 200)
    with pytest.raises(ValueError, match=rf"{n} facets, expected at most 200 for a full F×F matrix .*distances_from"):
        geodesic.facet_distances(small_tank, cache=tmp_path)
    assert not (tmp_path / "geodesic").exists()  # refused before anything was computed or stored


# ---------------------------------------------------------------------------------------------------
# Visibility counts per yaw (best-yaw table, library)
# ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["tank", "airliner"])
def test_yaw_counts_equal_the_views_of_every_pose(which, tank):
    """Camera.yaw_counts shares the range join and the occlusion rays among a position's yaws: its counts
    must be exactly those of Camera.views of all K × Y poses (the reference: one row per pose; the airliner at
    1200 facets), mapped facets and all facets, with and without occlusion."""
    from ipp.scenes import airliner
    from ipp.sensors import Camera
    from ipp.viewpoints import yaw_grid

    scene = tank if which == "tank" else airliner(facets=1200)
    positions = np.random.default_rng(3).uniform(scene.box[0], scene.box[1], (150, 3))
    yaws = yaw_grid(16)
    for camera in (Camera(), Camera(occlusion=False)):
        poses = np.column_stack([np.repeat(positions, len(yaws), axis=0), np.tile(yaws, len(positions))])
        views = camera.views(scene, poses)
        pose_of_entry = np.repeat(np.arange(len(poses)), views.counts)
        mapped = np.bincount(pose_of_entry, weights=scene.mapped[views.facets], minlength=len(poses))
        np.testing.assert_array_equal(camera.yaw_counts(scene, positions, yaws, scene.mapped),
                                      mapped.reshape(len(positions), len(yaws)))
        np.testing.assert_array_equal(camera.yaw_counts(scene, positions, yaws),
                                      views.counts.reshape(len(positions), len(yaws)))
        assert mapped.sum() > 500  # the positions see something


# ---------------------------------------------------------------------------------------------------
# 100k facets through every scene precomputation
# ---------------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_a_100k_facet_tank_goes_through_every_scene_stage(tmp_path):
    """Scene, heat-method landmark rows, ESDF, viewpoint library, best-yaw table, visibility of library poses,
    the coverage planner's route, then a 10 s ipp trial of the real sweep with map=lowrank prior=lbmatern
    (basis, fusion, proxy planning, records and frames) on a 100k-facet tank (minutes: ``python -m pytest -m
    slow``; the same stages are timed by ``python -m ipp.bench --full``)."""
    from ipp.planners import World
    from ipp.planners.coverage import CoveragePlanner

    scene = cylinder_tank(facets=100_000)
    assert abs(scene.n_facets - 100_000) <= 1000 and scene.watertight
    rows = geodesic.distances_from(scene, [0, 50_000], method="heat")
    assert rows.shape == (2, scene.n_facets) and np.isfinite(rows).all() and rows.max() < 60.0
    world = World.build(scene, cache=tmp_path)
    assert len(world.library) > 0 and world.esdf.values.dtype == np.float32
    views = world.camera.views(scene, world.library.poses[:5])
    assert np.array_equal(views.indptr, world.library.views.indptr[:6] - world.library.views.indptr[0])
    yaws = world.yaws(world.library.positions[:5])
    assert np.isfinite(yaws).all()
    route = CoveragePlanner().route(world, scene.start, 120.0)
    assert len(route) >= 2
    # the mission stages: the real sweep (Hydra, records, _aux) with the low-rank map on the same size
    out = tmp_path / "results"
    command = [sys.executable, "-m", "ipp.sweep", "scene=cylinder", "scene.facets=100000", "map=lowrank",
               "prior=lbmatern", "planner=ipp", "trials=1", "budget=10", f"results_dir={out}",
               f"cache_dir={tmp_path / 'cache'}", "n_jobs=1"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    (trial,) = out.glob("*.parquet")
    records, meta = pd.read_parquet(trial), read_metadata(trial)
    assert meta["map"]["kind"] == "lowrank" and meta["map"]["rank"] < 1000 and len(records) >= 2
    assert records["trace"].is_monotonic_decreasing and np.isfinite(records[["rmse", "nll"]]).all().all()
    frames = out / "_aux" / f"{trial.stem}.frames.parquet"
    assert frames.stat().st_size < 32e6 * 1.1  # records.frames_mb = 32, float32
