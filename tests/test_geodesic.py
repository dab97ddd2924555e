"""Tests of ipp.geodesic: d_g between facet centres (paper Eq. 1), against closed forms and for the cache."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import numpy as np
import pytest
import trimesh

import ipp.geodesic as geodesic
from ipp.cache import content_hash
from ipp.scenes import _scene, cylinder_tank

BOX = [[-20, -20, -20], [20, 20, 20]]


def plate(cells: int = 7, size: float = 4.0, jitter: float = 0.2, offset=(0.0, 0.0, 0.0), seed: int = 0):
    """A flat square in z = offset[2], triangulated on a grid with jittered interior vertices.

    The square is convex, so its geodesics are straight segments: d_g = Euclidean distance.
    """
    rng = np.random.default_rng(seed)
    u = np.linspace(0.0, size, cells + 1)
    x, y = np.meshgrid(u, u, indexing="ij")
    xy = np.column_stack([x.ravel(), y.ravel()])
    interior = (xy > 0).all(axis=1) & (xy < size).all(axis=1)
    xy[interior] += rng.uniform(-jitter, jitter, (interior.sum(), 2)) * size / cells
    vertices = np.column_stack([xy, np.zeros(len(xy))]) + np.asarray(offset)
    index = np.arange((cells + 1) ** 2).reshape(cells + 1, cells + 1)
    faces = []
    for i in range(cells):
        for j in range(cells):
            a, b, c, d = index[i, j], index[i + 1, j], index[i + 1, j + 1], index[i, j + 1]
            # Alternate the diagonal so the triangulation is not a single direction.
            faces += [(a, b, c), (a, c, d)] if (i + j) % 2 else [(a, b, d), (b, c, d)]
    return trimesh.Trimesh(vertices, np.array(faces), process=False)


def plate_scene(mesh: trimesh.Trimesh, name: str = "plate"):
    return _scene(name, mesh, np.ones(len(mesh.faces), dtype=bool), BOX)


@pytest.fixture(scope="module")
def small_tank():
    return cylinder_tank(facets=300)


@pytest.fixture(scope="module")
def small_distances(small_tank, tmp_path_factory):
    return geodesic.facet_distances(small_tank, cache=tmp_path_factory.mktemp("cache"))


def entry_path(scene, cache: Path) -> Path:
    """Where the entry must be: keyed on the geometry (vertices, faces) and the algorithm, nothing else."""
    key = content_hash(content_hash(scene.vertices, scene.faces), geodesic.ALGORITHM)
    return Path(cache) / "geodesic" / f"{key}.npz"


# ---------------------------------------------------------------------------------------------------
# Properties of the matrix
# ---------------------------------------------------------------------------------------------------

def test_symmetric_zero_diagonal_nonnegative(small_tank, small_distances):
    distances = small_distances
    assert distances.shape == (small_tank.n_facets, small_tank.n_facets)
    assert distances.dtype == np.float64
    assert np.isfinite(distances).all()  # the tank is one connected surface
    assert np.array_equal(distances, distances.T)
    assert np.all(np.diag(distances) == 0.0)
    off = ~np.eye(len(distances), dtype=bool)
    assert distances[off].min() > 0.0  # distinct centres are at positive distance
    # A surface path is never shorter than the straight line between its ends.
    chord = np.linalg.norm(small_tank.centers[:, None] - small_tank.centers[None], axis=-1)
    assert np.all(distances >= chord - 1e-9)


def test_exact_solver_is_nearly_symmetric_before_averaging(small_tank, small_distances):
    """MMP is exact, so rows from single sources already agree with the columns to rounding."""
    sources = np.array([0, 57, 140, 299])
    rows = geodesic.distances_from(small_tank, sources)
    gap = np.abs(rows - small_distances[sources]).max()
    print(f"max |row - symmetrised row| = {gap:.2e} m")
    assert gap < 1e-9


def test_triangle_inequality(small_distances):
    rng = np.random.default_rng(0)
    i, j, k = rng.integers(0, len(small_distances), (3, 20_000))
    violation = small_distances[i, k] - (small_distances[i, j] + small_distances[j, k])
    assert violation.max() <= 1e-9


# ---------------------------------------------------------------------------------------------------
# Closed forms
# ---------------------------------------------------------------------------------------------------

def test_cylinder_side_matches_unrolled_distance():
    """Default tank (2224 facets, r = 6, h = 20): polyhedral d_g vs the smooth cylinder's hypot(r·Δθ, Δz).

    Which pairs: both centres on the side (0 < z < h, near-horizontal normal). On the smooth tank the side is
    a flat cylinder, so among paths that stay on the side the shortest is the unrolled segment
    hypot(r·Δθ, Δz) with Δθ ∈ [0, π]. A path that leaves the side must climb to the top rim (z = h) or
    descend to the bottom rim (z = 0); since |dz/ds| <= 1 it is at least min(2h − z_i − z_j, z_i + z_j)
    long. So the unrolled segment is the true geodesic whenever it is shorter than that bound; we keep pairs
    below 0.9 × the bound so the faceted surface, whose geodesics differ slightly, cannot prefer a cap.

    Sources are 40 random side facets (one MMP run each, all F targets) to keep the test fast; the cached
    full matrix is built from the same rows (see the symmetry test).
    """
    scene = cylinder_tank()
    radius, height = scene.info["radius"], scene.info["height"]
    centres = scene.centers
    z = centres[:, 2]
    side = np.flatnonzero((np.abs(scene.normals[:, 2]) < 0.2) & (z > 0) & (z < height))
    assert len(side) > 0.6 * scene.n_facets
    sources = np.random.default_rng(1).choice(side, 40, replace=False)
    polyhedral = geodesic.distances_from(scene, sources)[:, side]

    theta = np.arctan2(centres[:, 1], centres[:, 0])
    dtheta = np.abs(theta[sources, None] - theta[None, side])
    dtheta = np.minimum(dtheta, 2 * np.pi - dtheta)
    unrolled = np.hypot(radius * dtheta, z[sources, None] - z[None, side])
    via_caps = np.minimum(z[sources, None] + z[None, side], 2 * height - z[sources, None] - z[None, side])
    keep = (unrolled > 0) & (unrolled < 0.9 * via_caps)
    relative = np.abs(polyhedral[keep] - unrolled[keep]) / unrolled[keep]
    print(f"cylinder side: {keep.sum()} pairs, mean relative error {relative.mean():.3%}, "
          f"max {relative.max():.3%}")
    assert keep.sum() > 20_000
    assert relative.mean() <= 0.005


def test_flat_plate_equals_euclidean(tmp_path):
    scene = plate_scene(plate())
    distances = geodesic.facet_distances(scene, cache=tmp_path)
    euclidean = np.linalg.norm(scene.centers[:, None] - scene.centers[None], axis=-1)
    off = ~np.eye(len(distances), dtype=bool)
    relative = np.abs(distances[off] - euclidean[off]) / euclidean[off]
    assert relative.max() <= 1e-9
    assert np.all(np.diag(distances) == 0.0)


def test_disconnected_components_are_infinitely_far(tmp_path):
    """Two separate plates: inf across, each block the same as the plate alone (Matérn(inf) = 0)."""
    first, second = plate(cells=4, seed=1), plate(cells=3, offset=(10.0, 0.0, 1.0), seed=2)
    both = plate_scene(trimesh.util.concatenate([first, second]), "two plates")
    distances = geodesic.facet_distances(both, cache=tmp_path)
    n = len(first.faces)
    assert np.isinf(distances[:n, n:]).all() and np.isinf(distances[n:, :n]).all()
    alone = geodesic.facet_distances(plate_scene(first), cache=tmp_path)
    np.testing.assert_allclose(distances[:n, :n], alone, rtol=1e-12, atol=1e-12)
    assert np.isfinite(distances[n:, n:]).all()


def test_unreferenced_vertices_are_ignored(tmp_path):
    mesh = plate(cells=3)
    padded = trimesh.Trimesh(np.vstack([[[50.0, 50.0, 50.0]], mesh.vertices]), mesh.faces + 1, process=False)
    np.testing.assert_allclose(geodesic.facet_distances(plate_scene(padded), cache=tmp_path),
                               geodesic.facet_distances(plate_scene(mesh), cache=tmp_path), atol=1e-12)


def test_refinement_keeps_the_surface():
    scene = cylinder_tank(facets=300)
    points, faces, centre_ids = geodesic.refine_at_centroids(scene.vertices, scene.faces)
    assert len(faces) == 3 * scene.n_facets
    np.testing.assert_array_equal(points[centre_ids], scene.centers)
    refined = trimesh.Trimesh(points, faces, process=False)
    assert refined.area == pytest.approx(scene.mesh.area, rel=1e-12)
    # Every child lies in its parent's plane (same normal), so it is the same polyhedral surface.
    parent_normals = np.tile(scene.normals, (3, 1))
    assert np.all(np.einsum("ij,ij->i", refined.face_normals, parent_normals) > 1 - 1e-9)


# ---------------------------------------------------------------------------------------------------
# Cache
# ---------------------------------------------------------------------------------------------------

def test_second_call_reads_the_cache(tmp_path, monkeypatch):
    scene = plate_scene(plate(cells=4))
    first = geodesic.facet_distances(scene, cache=tmp_path)
    assert entry_path(scene, tmp_path).exists()

    def fail(*_arguments):
        raise AssertionError("recomputed although cached")

    monkeypatch.setattr(geodesic, "_compute", fail)
    np.testing.assert_array_equal(geodesic.facet_distances(scene, cache=tmp_path), first)
    # A new algorithm version is a new key: the old entry must not be reused.
    monkeypatch.setattr(geodesic, "ALGORITHM", "something-else")
    with pytest.raises(AssertionError, match="recomputed"):
        geodesic.facet_distances(scene, cache=tmp_path)


def test_corrupt_entry_is_rebuilt(tmp_path):
    scene = plate_scene(plate(cells=4))
    first = geodesic.facet_distances(scene, cache=tmp_path)
    path = entry_path(scene, tmp_path)
    path.write_bytes(b"not a zip file at all")
    np.testing.assert_array_equal(geodesic.facet_distances(scene, cache=tmp_path), first)
    with np.load(path) as data:
        np.testing.assert_array_equal(data["distances"], first)


def _worker(scene, cache, log, barrier, queue):
    real = geodesic._compute

    def logged(*arguments):
        with open(log, "a") as handle:
            handle.write("computed\n")
        return real(*arguments)

    geodesic._compute = logged  # this is a forked child: patching affects only it
    barrier.wait()
    queue.put(geodesic.facet_distances(scene, cache=cache))


def test_two_processes_compute_once(tmp_path, small_tank):
    context = multiprocessing.get_context("fork")
    barrier, queue = context.Barrier(2), context.Queue()
    log = tmp_path / "log.txt"
    workers = [context.Process(target=_worker, args=(small_tank, tmp_path / "cache", log, barrier, queue))
               for _ in range(2)]
    for worker in workers:
        worker.start()
    results = [queue.get(timeout=120) for _ in workers]  # drain before join: a full pipe blocks the child
    for worker in workers:
        worker.join(timeout=60)
        assert worker.exitcode == 0
    np.testing.assert_array_equal(results[0], results[1])
    folder = tmp_path / "cache" / "geodesic"
    assert len(list(folder.glob("*.npz"))) == 1
    assert not list(folder.glob("*.tmp"))
    assert log.read_text().count("computed") == 1


def test_rows_from_worker_processes_equal_one_process():
    """The parallel cold computation splits the sources over processes: each row is the same propagation,
    so the result must be bit-identical."""
    from ipp.geodesic import distances_from
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=300)
    sources = np.arange(0, scene.n_facets, 25)
    np.testing.assert_array_equal(distances_from(scene, sources, n_jobs=2), distances_from(scene, sources))


def test_changing_unmapped_below_reuses_the_geodesics(tmp_path, monkeypatch):
    """Geodesics depend on the surface only: a scene that maps other facets (``unmapped_below``) is a cache hit."""
    from ipp.scenes import from_file

    path = tmp_path / "tank.ply"
    cylinder_tank(facets=300).mesh.export(path)
    everything = from_file(path)
    first = geodesic.facet_distances(everything, cache=tmp_path / "cache")
    above_one_metre = from_file(path, unmapped_below=1.0)
    assert 0 < above_one_metre.mapped.sum() < everything.mapped.sum()
    assert above_one_metre.key != everything.key  # a different scene for the records ...
    assert above_one_metre.geometry_key == everything.geometry_key  # ... on the same surface

    def fail(*_arguments, **_keywords):
        raise AssertionError("geodesics recomputed although only the mapped facets changed")

    monkeypatch.setattr(geodesic, "_compute", fail)
    monkeypatch.setattr(geodesic, "_distances_from", fail)
    np.testing.assert_array_equal(geodesic.facet_distances(above_one_metre, cache=tmp_path / "cache"), first)


def test_available_cpus_reads_the_affinity_mask(monkeypatch):
    """A 1-CPU SLURM task (affinity {3}) on a 64-core node gets 1 worker, not 64; without an affinity call
    (macOS), os.cpu_count()."""
    import os

    from ipp.cache import available_cpus

    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {3}, raising=False)
    assert available_cpus() == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 5, 7}, raising=False)
    assert available_cpus() == 3
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)
    assert available_cpus() == 64
    monkeypatch.setattr(os, "cpu_count", lambda: None)
    assert available_cpus() == 1


def test_the_geodesic_pool_is_sized_by_the_affinity_mask(tmp_path, monkeypatch):
    import os

    monkeypatch.setattr(os, "cpu_count", lambda: 64)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {2, 3}, raising=False)
    scene = cylinder_tank(facets=geodesic.PARALLEL_MIN_FACETS + 200)  # large enough to go parallel
    seen = []

    def record(scene, n_jobs=1, method="exact"):
        seen.append(n_jobs)
        return {"distances": np.zeros((scene.n_facets, scene.n_facets))}

    monkeypatch.setattr(geodesic, "_compute", record)
    geodesic.facet_distances(scene, cache=tmp_path)
    assert seen == [2]
