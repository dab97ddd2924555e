"""Ground-truth fields: the heat and thermal solves and the CSV loader."""

import numpy as np
import pandas as pd
import pytest
import robust_laplacian

from ipp.fields import FieldError, from_csv, heat, normalize, thermal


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


# -- thermal ------------------------------------------------------------------------------------------

def towards_sun(rng):
    """The sun direction ``thermal`` draws first from its seed (default elevations 20-70°), written out."""
    elevation, azimuth = np.radians(rng.uniform(20.0, 70.0)), np.radians(rng.uniform(0.0, 360.0))
    return np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])


def band(scene, low, high):
    """Mapped facets whose centre height is between the ``low`` and ``high`` quantiles of mapped heights."""
    z = scene.centers[:, 2]
    lo, hi = np.quantile(z[scene.mapped], [low, high])
    return scene.mapped & (z >= lo) & (z <= hi)


def test_thermal_is_deterministic_per_seed_and_normalised(tank):
    first, again, other = thermal(tank, 4), thermal(tank, 4), thermal(tank, 5)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).max() > 0.1
    np.testing.assert_array_equal(thermal(tank, np.random.default_rng(4)), first)
    assert first.shape == (tank.n_facets,)
    assert first.min() == 0.0 and first.max() == 1.0


def test_thermal_solves_the_documented_model(small_tank):
    """An independent dense solve of (k L + M diag(h(z))) T = M q, with q = sun max(0, n·s) + diffuse + spots."""
    scene, seed = small_tank, 7
    kwargs = {"sun": 1.3, "diffuse": 0.2, "ground_cooling": 0.7, "base_height": 1.5, "sources": 2,
              "source_strength": 2.0, "source_width": 1.5, "conductivity": 0.8, "convection": 0.1}
    raw = thermal(scene, seed, normalized=False, **kwargs)
    rng = np.random.default_rng(seed)
    s = towards_sun(rng)
    spots = scene.centers[rng.choice(np.flatnonzero(scene.mapped), size=2, replace=False)]
    strengths = 2.0 * rng.uniform(0.5, 1.0, size=2)
    facet_flux = 1.3 * np.clip(scene.normals @ s, 0, None) + 0.2
    # Load of a per-facet flux on linear hat functions: each vertex gets a third of each adjacent facet's.
    load = np.zeros(len(scene.vertices))
    for face, area, q in zip(scene.faces, scene.areas, facet_flux, strict=True):
        load[face] += area * q / 3
    stiffness, mass = robust_laplacian.mesh_laplacian(scene.vertices, scene.faces)
    spot_flux = sum(w * np.exp(-((scene.vertices - p) ** 2).sum(1) / (2 * 1.5**2)) for p, w in zip(spots, strengths,
                                                                                                    strict=True))
    load += mass @ spot_flux
    height = scene.vertices[:, 2] - scene.vertices[:, 2].min()
    loss = np.diag((0.1 + 0.7 * np.exp(-height / 1.5)) * mass.diagonal())
    vertex_temperature = np.linalg.solve(0.8 * stiffness.toarray() + loss, load)
    np.testing.assert_allclose(raw, vertex_temperature[scene.faces].mean(axis=1), rtol=1e-8)
    np.testing.assert_allclose(thermal(scene, seed, **kwargs), normalize(raw), atol=1e-15)


def test_thermal_diffuse_only_without_ground_is_the_closed_form_constant(tank):
    """No sun, sources or ground: T = diffuse / convection everywhere (the Laplacian of a constant is 0)."""
    kwargs = {"sun": 0.0, "sources": 0, "ground_cooling": 0.0, "diffuse": 0.4, "convection": 0.1}
    np.testing.assert_allclose(thermal(tank, 0, normalized=False, **kwargs), 4.0, rtol=1e-9)
    np.testing.assert_array_equal(thermal(tank, 0, **kwargs), 0.0)  # constant: zeros, not stretched rounding


def test_thermal_ground_cooling_makes_temperature_rise_with_height(tank):
    """Diffuse heat and ground cooling only: on the axisymmetric tank T is (nearly) a monotone function of z."""
    field = thermal(tank, 0, sun=0.0, sources=0)
    z = tank.centers[:, 2]
    order = np.argsort(z[tank.mapped])
    ranks = np.empty_like(order)
    ranks[np.argsort(field[tank.mapped][order], kind="stable")] = np.arange(len(order))
    assert np.corrcoef(ranks, np.arange(len(order)))[0, 1] > 0.99  # Spearman rank correlation with height
    assert field[band(tank, 0, 0.1)].mean() < 0.3 < 0.8 < field[band(tank, 0.9, 1)].mean()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_thermal_sun_facing_side_is_warmer_than_the_shadow_side(tank, seed):
    """Sun only: at mid height the side facing the seeded sun is warm, the far side cool, and the warm side
    points along the sun's azimuth."""
    field = thermal(tank, seed, diffuse=0.0, sources=0, ground_cooling=0.0)
    s = towards_sun(np.random.default_rng(seed))
    middle = band(tank, 0.3, 0.7) & (np.abs(tank.normals[:, 2]) < 0.1)  # the side wall
    facing = tank.normals @ s
    lit, shadow = field[middle & (facing > 0.3)], field[middle & (facing < -0.3)]
    print(f"seed {seed}: lit {lit.mean():.3f} shadow {shadow.mean():.3f}")
    assert lit.mean() > shadow.mean() + 0.2
    assert lit.min() > shadow.max()
    warm = ((field[middle] - field[middle].mean())[:, None] * tank.normals[middle, :2]).sum(axis=0)
    cosine = warm @ s[:2] / (np.linalg.norm(warm) * np.linalg.norm(s[:2]))
    assert cosine > np.cos(np.radians(10))


def test_thermal_is_smooth_compared_with_a_shuffled_field(tank):
    """Neighbouring facets differ far less than random pairs of the same values (a shuffled field)."""
    adjacent = tank.mesh.face_adjacency
    rng = np.random.default_rng(0)
    for seed in range(3):
        field = thermal(tank, seed)
        jump = np.abs(field[adjacent[:, 0]] - field[adjacent[:, 1]]).mean()
        shuffled = rng.permutation(field)
        shuffled_jump = np.abs(shuffled[adjacent[:, 0]] - shuffled[adjacent[:, 1]]).mean()
        print(f"seed {seed}: neighbour jump {jump:.4f}, shuffled {shuffled_jump:.3f}, sd {field.std():.3f}")
        assert jump < shuffled_jump / 10
        assert jump < field.std() / 10


def test_thermal_statistics_on_the_tank_are_like_a_thermal_study(tank):
    """Broad, like the authors' SolidWorks tank field (mean 0.53, sd 0.22) — unlike heat (mean ≈ 0.24)."""
    means, sds, bases, tops = [], [], [], []
    for seed in range(5):
        field = thermal(tank, seed)
        means.append(field[tank.mapped].mean())
        sds.append(field[tank.mapped].std())
        bases.append(field[band(tank, 0, 0.1)].mean())
        tops.append(field[band(tank, 0.9, 1)].mean())
    print(f"mean {np.mean(means):.3f} sd {np.mean(sds):.3f} base {np.mean(bases):.2f} top {np.mean(tops):.2f}")
    assert 0.45 <= np.mean(means) <= 0.6
    assert all(0.18 <= sd <= 0.26 for sd in sds)
    assert max(bases) < 0.25 and min(tops) > 0.7
    heat_means = [heat(tank, seed)[tank.mapped].mean() for seed in range(5)]
    assert np.mean(heat_means) < np.mean(means) - 0.2


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"sources": -1}, "sources=-1, expected a count >= 0"),
    ({"convection": 0.0}, "convection=0.0, expected a positive number"),
    ({"base_height": -2.0}, "base_height=-2.0, expected a positive number"),
    ({"diffuse": -0.1}, "diffuse=-0.1, expected a number >= 0"),
    ({"sun": float("nan")}, "sun=nan, expected a number >= 0"),
    ({"sun_elevation_min": 50.0, "sun_elevation_max": 30.0}, r"sun_elevation_min=50.0, sun_elevation_max=30.0, "
                                                             r"expected 0 <= min <= max <= 90 degrees"),
    ({"sun_elevation_max": 120.0}, "sun_elevation_max=120.0"),
])
def test_thermal_bad_arguments(small_tank, kwargs, message):
    with pytest.raises(FieldError, match=message):
        thermal(small_tank, 0, **kwargs)


def test_normalize_treats_a_field_constant_to_rounding_as_constant():
    np.testing.assert_array_equal(normalize(np.array([6.25, 6.25 * (1 + 1e-15), 6.25])), 0.0)
    np.testing.assert_allclose(normalize(np.array([1.0, 2.0, 3.0])), [0.0, 0.5, 1.0])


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


def test_gp_field_is_a_draw_of_the_mesh_gp(small_tank):
    """field=gp: deterministic per seed, unnormalised, and its draws have the prior's covariance: over 200 draws
    the sample covariance S (known mean) is within 3× the expected Frobenius error √((‖P‖² + Tr(P)²) / n) of
    P = mgp(σ_f², l), and nearer P than the prior at twice the length scale."""
    from threadpoolctl import threadpool_limits

    from ipp.fields import gp
    from ipp.priors import mgp

    with threadpool_limits(limits=1):  # as in a sweep's jobs (xdist workers share 2 cores)
        _check_gp_draws(small_tank, gp, mgp)


def _check_gp_draws(small_tank, gp, mgp):
    first, again = gp(small_tank, 3, lengthscale=2.0, variance=0.7, mean=0.1), gp(small_tank, 3, lengthscale=2.0,
                                                                                  variance=0.7, mean=0.1)
    np.testing.assert_array_equal(first, again)
    assert first.shape == (small_tank.n_facets,) and (first.min() < 0 or first.max() > 1)  # not normalised
    normalised = gp(small_tank, 3, lengthscale=2.0, variance=0.7, normalized=True)
    assert normalised.min() == 0.0 and normalised.max() == 1.0
    rng = np.random.default_rng(0)
    draws = np.array([gp(small_tank, rng, lengthscale=2.0, variance=0.7, mean=0.1) for _ in range(200)]) - 0.1
    sample = draws.T @ draws / len(draws)
    truth, other = mgp(small_tank, 0.7, 2.0).cov, mgp(small_tank, 0.7, 4.0).cov
    expected = np.sqrt((np.sum(truth**2) + np.trace(truth) ** 2) / len(draws))
    error = np.linalg.norm(sample - truth)
    print(f"gp field: ‖S − P‖ = {error:.2f}, expected {expected:.2f}, vs 2l prior {np.linalg.norm(sample - other):.2f}")
    assert error <= 3 * expected
    assert np.linalg.norm(sample - other) > 1.5 * error


def test_gp_field_bad_arguments(small_tank):
    from ipp.fields import gp

    with pytest.raises(FieldError, match="gp: kernel='rbf', expected one of mgp, lbmatern"):
        gp(small_tank, 0, kernel="rbf")
    with pytest.raises(FieldError, match="gp: lengthscale=-1.0, expected a positive number"):
        gp(small_tank, 0, lengthscale=-1.0)


def test_gp_field_uses_the_configured_geodesic_method_and_cache_dir(small_tank, tmp_path):
    """Issue 24 item 5: field=gp with ``geodesic.method=heat`` draws μ0 + L z with L the Cholesky factor of the
    repaired Matérn of the heat method's distances (+ jitter; built here from the distances, to 1e-9), z from the
    seed; the prior cache is ``cache_dir`` (the entries land there), and ``cache_dir`` is not a setting: the
    config hash does not change with it (it did while field.cache interpolated it)."""
    from hydra import compose, initialize_config_module

    from ipp.fields import GP_JITTER
    from ipp.geodesic import facet_distances
    from ipp.priors import MEAN, VARIANCE, matern32, nearest_psd
    from ipp.sweep import _call, component, config_hash, trial_streams

    def composed(cache):
        with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
            return compose(config_name="config", overrides=["field=gp", "geodesic.method=heat", f"cache_dir={cache}"])

    cfg = composed(tmp_path / "cache")
    truth = _call(component(cfg, "field"), trial_streams(0, 0)["field"], scene=small_tank)
    assert list((tmp_path / "cache" / "prior").glob("*.npz"))  # the field's prior entry is in cache_dir
    distances = facet_distances(small_tank, cache=tmp_path / "cache", method="heat")
    cov = VARIANCE * nearest_psd(matern32(distances, 1.0))[0] + GP_JITTER * VARIANCE * np.eye(small_tank.n_facets)
    z = trial_streams(0, 0)["field"].standard_normal(small_tank.n_facets)
    np.testing.assert_allclose(truth, MEAN + np.linalg.cholesky(cov) @ z, rtol=0, atol=1e-9)
    exact = nearest_psd(matern32(facet_distances(small_tank, cache=tmp_path / "cache", method="exact"), 1.0))[0]
    assert np.abs(cov - VARIANCE * exact).max() > 1e-3  # auto (the old default) is exact on 388 facets
    assert config_hash(cfg) == config_hash(composed(tmp_path / "elsewhere"))
