"""Ground-truth fields: the heat solve and the CSV loader."""

import numpy as np
import pandas as pd
import pytest
import robust_laplacian

from ipp.fields import FieldError, from_csv, heat


def test_heat_is_deterministic_per_seed_and_normalised(tank):
    first, again, other = heat(tank, 4), heat(tank, 4), heat(tank, 5)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    assert first.shape == (tank.n_facets,)
    assert first.min() == 0.0 and first.max() == 1.0


def test_heat_accepts_a_generator_like_a_seed(tank):
    np.testing.assert_array_equal(heat(tank, np.random.default_rng(9)), heat(tank, 9))


def test_heat_is_smooth_across_neighbouring_facets(tank):
    field = heat(tank, 1)
    adjacent = tank.mesh.face_adjacency
    jumps = np.abs(field[adjacent[:, 0]] - field[adjacent[:, 1]])
    spacing = np.linalg.norm(tank.centers[adjacent[:, 0]] - tank.centers[adjacent[:, 1]], axis=1)
    print(f"heat: neighbour jump max {jumps.max():.3f}, median {np.median(jumps):.4f} over {spacing.mean():.2f} m")
    assert jumps.max() < 0.2  # of a [0, 1] field, between centres ~0.6 m apart
    assert np.median(jumps) < 0.01


def test_heat_solves_the_steady_state_equation(tank):
    """Residual of (k L + h M) T = M q with an independent dense solve of the same FEM system."""
    raw = heat(tank, 2, normalized=False, conductivity=2.0, convection=0.2)
    stiffness, mass = robust_laplacian.mesh_laplacian(tank.vertices, tank.faces)
    rng = np.random.default_rng(2)
    spots = tank.centers[rng.choice(np.flatnonzero(tank.mapped), size=3, replace=False)]
    strengths = rng.uniform(0.5, 1.0, size=3)
    flux = sum(s * np.exp(-((tank.vertices - p) ** 2).sum(1) / (2 * 2.0**2)) for p, s in zip(spots, strengths,
                                                                                             strict=True))
    vertex_temperature = np.linalg.solve((2.0 * stiffness + 0.2 * mass).toarray(), mass @ flux)
    np.testing.assert_allclose(raw, vertex_temperature[tank.faces].mean(axis=1), rtol=1e-8)
    # Energy balance: convected heat equals injected heat (the Laplacian conserves it).
    assert (0.2 * mass @ vertex_temperature).sum() == pytest.approx((mass @ flux).sum(), rel=1e-8)


def test_heat_hot_spots_are_near_the_sources(tank):
    field = heat(tank, 3, sources=1)
    rng = np.random.default_rng(3)
    spot = tank.centers[rng.choice(np.flatnonzero(tank.mapped), size=1, replace=False)][0]
    assert np.linalg.norm(tank.centers[np.argmax(field)] - spot) < 1.5


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"sources": 0}, "sources=0, expected at least 1"),
    ({"convection": -1.0}, "convection=-1.0, expected a positive number"),
])
def test_heat_bad_arguments(tank, kwargs, message):
    with pytest.raises(FieldError, match=message):
        heat(tank, 0, **kwargs)


# -- from_csv -----------------------------------------------------------------------------------------

def export(tank, path, values, scale=1.0, jitter=0.0, rng=None):
    """Write a point cloud like an FEA nodal export: the mesh vertices (in file units) and values."""
    points = tank.vertices / scale
    if jitter:
        points = points + rng.normal(0, jitter, points.shape)
    pd.DataFrame({"x": points[:, 0], "y": points[:, 1], "z": points[:, 2], "value": values}).to_csv(path,
                                                                                                  index=False)
    return path


def test_from_csv_takes_nearest_point_and_normalises(tank, tmp_path):
    ids = np.arange(len(tank.vertices), dtype=float)  # value = point id, so the pick is visible
    path = export(tank, tmp_path / "t.csv", ids, scale=0.001)  # millimetres
    raw = from_csv(tank, path, scale=0.001, normalized=False)
    # Oracle: brute-force distances; a centroid can be equidistant to its 3 vertices, so compare distances.
    squared = ((tank.centers[:, None] - tank.vertices[None]) ** 2).sum(2)
    picked = squared[np.arange(tank.n_facets), raw.astype(int)]
    np.testing.assert_allclose(picked, squared.min(axis=1), rtol=1e-9, atol=1e-12)
    field = from_csv(tank, path, scale=0.001)
    np.testing.assert_allclose(field, (raw - raw.min()) / (raw.max() - raw.min()), atol=1e-15)


def test_from_csv_accepts_spaces_and_case_in_header(tank, tmp_path):
    path = tmp_path / "h.csv"
    rows = "\n".join(f"{x}, {y}, {z}, {z}" for x, y, z in tank.vertices)
    path.write_text("X, Y, Z, Value\n" + rows + "\n")
    assert from_csv(tank, path).max() == 1.0


def write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize(("make", "message"), [
    (lambda d: d / "none.csv", "does not exist"),
    (lambda d: write(d / "empty.csv", ""), "is empty"),
    (lambda d: write(d / "header.csv", "x,y,z,value\n"), "has no rows"),
    (lambda d: write(d / "cols.csv", "x,y,temp\n1,2,3\n"), r"lacks columns \['z', 'value'\]"),
    (lambda d: write(d / "text.csv", "x,y,z,value\n1,2,3,hot\n"), "row 2: value='hot', expected a number"),
    (lambda d: write(d / "nan.csv", "x,y,z,value\n1,2,3,4\n1,2,nan,4\n"), "row 3: z is NaN/inf"),
    (lambda d: write(d / "blank.csv", "x,y,z,value\n1,2,3,4\n1,2,,4\n"), "row 3: z is NaN/inf or blank"),
])
def test_from_csv_bad_input(tank, tmp_path, make, message):
    with pytest.raises(FieldError, match=message):
        from_csv(tank, make(tmp_path))


def test_from_csv_wrong_units_reports_the_distance(tank, tmp_path):
    path = export(tank, tmp_path / "mm.csv", np.arange(len(tank.vertices)), scale=0.001)
    with pytest.raises(FieldError, match=r"m from the nearest point, expected at most 1.\d+ m \(wrong units"):
        from_csv(tank, path)  # forgot scale=0.001: the cloud is 1000x too large
