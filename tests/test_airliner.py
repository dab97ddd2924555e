"""The coarse 747-like airliner mesh: closed, outward, the right size, even facets, mapped top only."""

import time

import numpy as np
import pytest
import trimesh

from ipp import _airliner, _cleanup
from ipp._airliner import GROUND_CLEARANCE, UNMAPPED_BELOW_HORIZON_DEG, airliner_mesh

TARGET_FACETS = 3616


@pytest.fixture(scope="module")
def airliner():
    start = time.perf_counter()
    mesh, mapped = airliner_mesh()
    print(f"\nairliner_mesh(): {len(mesh.faces)} facets in {time.perf_counter() - start:.2f} s")
    return mesh, mapped


def aspect_ratios(mesh: trimesh.Trimesh) -> np.ndarray:
    """Longest edge² / area, scaled to 1 for an equilateral triangle (a naive reference)."""
    tri = mesh.triangles
    longest = np.max([np.sum((tri[:, i] - tri[:, (i + 1) % 3]) ** 2, axis=1) for i in range(3)], axis=0)
    return np.sqrt(3) * longest / (4 * mesh.area_faces)


def test_facet_count_within_ten_percent(airliner):
    mesh, _ = airliner
    assert abs(len(mesh.faces) - TARGET_FACETS) <= 0.10 * TARGET_FACETS, len(mesh.faces)


def test_single_closed_manifold_with_consistent_winding(airliner):
    mesh, _ = airliner
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.body_count == 1
    assert mesh.volume > 0
    # A 747 is mostly fuselage: a 70.7 m tube of ~6.7 m diameter holds ~2300 m³; the wings add a few hundred.
    assert 1800 < mesh.volume < 3200, mesh.volume
    assert mesh.area_faces.min() > 1e-4  # no degenerate facets left by the boolean
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64


def test_normals_point_outward(airliner):
    mesh, _ = airliner
    centres, normals = mesh.triangles_center, mesh.face_normals
    outside = mesh.contains(centres + 5e-3 * normals)
    inside = mesh.contains(centres - 1e-3 * normals)
    assert not outside.any(), np.flatnonzero(outside)
    # The trailing edges are a few millimetres thick near their tips, so allow a handful of misses inward.
    assert inside.mean() > 0.995, (~inside).sum()


def test_overall_dimensions_and_placement(airliner):
    mesh, _ = airliner
    lo, hi = mesh.bounds
    length, span, height = hi - lo
    assert length == pytest.approx(70.7, rel=0.05)
    assert span == pytest.approx(64.0, rel=0.05)
    assert height == pytest.approx(16.0, rel=0.10)
    assert lo[2] == pytest.approx(GROUND_CLEARANCE, abs=1e-9)
    assert np.allclose((lo + hi)[:2] / 2, 0.0, atol=1e-6)  # centred in x and y
    # Nose toward +x: the fin top (highest vertex) is at the tail, and the nose cone is narrow.
    top = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    assert top[0] < -0.3 * length
    nose = mesh.vertices[mesh.vertices[:, 0] > hi[0] - 1.0]
    assert np.ptp(nose[:, 1]) < 0.5 * 6.5
    # Both wing tips (the span extremes) are swept back and raised alike by the dihedral.
    tips = [mesh.vertices[np.abs(mesh.vertices[:, 1] - y) < 1e-6] for y in (lo[1], hi[1])]
    for tip in tips:
        assert tip[:, 0].max() < 0.0  # swept: the tip lies aft of the middle
        assert tip[:, 2].min() > GROUND_CLEARANCE + 3.0  # dihedral: well above the belly
    assert tips[0][:, [0, 2]].mean(axis=0) == pytest.approx(tips[1][:, [0, 2]].mean(axis=0), abs=1e-6)


def test_sizes_scale_per_axis():
    mesh, mapped = airliner_mesh(length=60.0, span=70.0, height=18.0, facets=2000)
    lo, hi = mesh.bounds
    assert hi - lo == pytest.approx([60.0, 70.0, 18.0], rel=0.01)
    assert lo[2] == pytest.approx(GROUND_CLEARANCE, abs=1e-9)
    assert abs(len(mesh.faces) - 2000) <= 200
    assert mesh.is_watertight and mesh.is_winding_consistent and mapped.shape == (len(mesh.faces),)


def test_mapped_mask_excludes_downward_facets_and_includes_the_top(airliner):
    mesh, mapped = airliner
    nz = mesh.face_normals[:, 2]
    assert mapped.shape == (len(mesh.faces),) and mapped.dtype == bool
    threshold = -np.sin(np.radians(UNMAPPED_BELOW_HORIZON_DEG))
    np.testing.assert_array_equal(mapped, nz >= threshold)
    assert not mapped[nz < -0.9].any()  # belly bottom, wing and tailplane undersides
    assert mapped[nz > 0].all()  # everything facing up, down to the horizon
    # The belly's lowest facets are out, the crown and fin top in.
    z = mesh.triangles_center[:, 2]
    assert not mapped[z < GROUND_CLEARANCE + 0.2].any()
    assert mapped[z > mesh.bounds[1, 2] - 0.5].all()
    # Undersides are about a third of an airliner's skin: not none, not most.
    unmapped_area = mesh.area_faces[~mapped].sum() / mesh.area
    assert 0.2 < unmapped_area < 0.45, unmapped_area


def test_facets_are_even_in_shape_and_size(airliner):
    mesh, _ = airliner
    aspect = aspect_ratios(mesh)
    area = mesh.area_faces
    spread = area.max() / np.median(area)
    print(f"\nworst aspect ratio {aspect.max():.2f} (equilateral = 1; 99th percentile "
          f"{np.percentile(aspect, 99):.2f}), area max/median {spread:.2f}, "
          f"min/median {area.min() / np.median(area):.3f}")
    np.testing.assert_allclose(aspect, _cleanup.aspect(mesh.triangles), rtol=1e-9)
    assert aspect.max() < 6.0
    assert np.percentile(aspect, 99) < 3.0
    assert spread < 2.0


def test_cleanup_keeps_the_solid_of_the_exact_union():
    """Points the clean-up moved from inside to outside (or back) lie within its tolerance of the
    exact boolean union's surface."""
    scale, edge = _airliner._Scale(1.0, 1.0, 1.0), _airliner._REF_EDGE
    surfaces = (_airliner._WING, _airliner._TAILPLANE, _airliner._FIN)
    parts = [_airliner._fuselage(scale, edge)]
    parts += [_airliner._lifting_surface(s, scale, edge) for s in surfaces]
    exact = _airliner._union(parts)
    cleaned = _airliner._clean(exact, edge)
    assert len(cleaned.faces) < len(exact.faces)  # slivers were removed
    lo, hi = exact.bounds
    axes = [np.linspace(lo[d], hi[d], n) for d, n in enumerate((90, 80, 30))]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    differ = exact.contains(grid) != cleaned.contains(grid)
    assert differ.mean() < 1e-3
    # embree's answer for a point whose ray grazes an edge can change with its parallel BVH build (a CI run under
    # load once put one point 1.02 m from the surface): the few points it calls different are decided again by
    # trimesh's exact triangle intersector, deterministic
    points = grid[differ]
    exact_inside = trimesh.ray.ray_triangle.RayMeshIntersector(exact).contains_points(points)
    cleaned_inside = trimesh.ray.ray_triangle.RayMeshIntersector(cleaned).contains_points(points)
    points = points[exact_inside != cleaned_inside]
    if len(points):
        _, distance, _ = trimesh.proximity.closest_point(exact, points)
        assert distance.max() <= _airliner._CLEAN_TOLERANCE * edge + 1e-6


def test_deterministic(airliner):
    mesh, mapped = airliner
    again, mapped_again = airliner_mesh()
    np.testing.assert_array_equal(mesh.vertices, again.vertices)
    np.testing.assert_array_equal(mesh.faces, again.faces)
    np.testing.assert_array_equal(mapped, mapped_again)


@pytest.mark.parametrize("kwargs", [dict(length=0.0), dict(span=-1.0), dict(height=float("nan")),
                                    dict(facets=10)])
def test_rejects_bad_arguments(kwargs):
    with pytest.raises(ValueError, match="airliner_mesh"):
        airliner_mesh(**kwargs)
