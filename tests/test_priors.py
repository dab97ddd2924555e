"""Priors: Matérn 3/2 (Eq. 1) closed form, PSD repair, trace matching (§V-B), the Laplace–Beltrami Matérn."""

import numpy as np
import pytest

from ipp.geodesic import facet_distances
from ipp.priors import LENGTHSCALE, VARIANCE, identity, lbmatern, matern32, mgp, mgp_trace, nearest_psd, spd


def test_default_hyperparameters_are_the_authors():
    assert VARIANCE == np.exp(0.3) ** 2 and VARIANCE == pytest.approx(1.8221, abs=1e-4)
    assert LENGTHSCALE == np.exp(1.3) and LENGTHSCALE == pytest.approx(3.6693, abs=1e-4)


def test_matern32_closed_form_values():
    d = np.array([0.0, 1.0, 3.67, 10.0, np.inf])
    r = np.sqrt(3) * d[:-1] / 3.67
    want = 1.82 * (1 + r) * np.exp(-r)
    np.testing.assert_allclose(matern32(d, 1.82, 3.67)[:-1], want, rtol=1e-15)
    assert matern32(d, 1.82, 3.67)[0] == 1.82 and matern32(d, 1.82, 3.67)[-1] == 0.0


def test_nearest_psd_clips_negative_eigenvalues_and_reports_the_correction():
    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    eigenvalues = np.array([-0.3, -0.1, 0.2, 0.5, 1.0, 2.0])
    matrix = (basis * eigenvalues) @ basis.T
    repaired, min_eig, correction = nearest_psd(matrix)
    np.testing.assert_allclose(repaired, (basis * np.maximum(eigenvalues, 0)) @ basis.T, atol=1e-13)
    assert min_eig == pytest.approx(-0.3, abs=1e-13)
    assert correction == pytest.approx(np.linalg.norm(repaired - matrix), rel=1e-12)
    assert correction == pytest.approx(np.hypot(0.3, 0.1), rel=1e-12)
    # Frobenius-nearest: no other PSD matrix tried is closer.
    for _ in range(50):
        other = rng.standard_normal((6, 3))
        assert np.linalg.norm(other @ other.T + repaired - matrix) >= correction - 1e-12


def test_nearest_psd_leaves_a_psd_matrix_unchanged():
    rng = np.random.default_rng(1)
    factor = rng.standard_normal((5, 5))
    matrix = factor @ factor.T
    repaired, min_eig, correction = nearest_psd(matrix)
    np.testing.assert_allclose(repaired, matrix, atol=1e-13)
    assert correction == 0.0 and min_eig > 0


def test_mgp_is_matern_of_geodesics_repaired_to_psd(small_tank):
    prior = mgp(small_tank)
    kernel = matern32(facet_distances(small_tank), VARIANCE, LENGTHSCALE)
    eigenvalues = np.linalg.eigvalsh(prior.cov)
    print(f"mgp on {small_tank.n_facets} facets: min eigenvalue before repair {prior.min_eigenvalue:.3e}, "
          f"correction {prior.correction:.3e} (Frobenius), kernel norm {np.linalg.norm(kernel):.1f}")
    assert np.array_equal(prior.cov, prior.cov.T)
    assert eigenvalues[0] >= -1e-12 * np.trace(prior.cov)
    assert prior.min_eigenvalue == pytest.approx(np.linalg.eigvalsh(kernel)[0], abs=1e-9)
    assert np.linalg.norm(prior.cov - kernel) == pytest.approx(prior.correction, rel=1e-6, abs=1e-12)
    assert prior.correction <= 1e-2 * np.linalg.norm(kernel)  # a small repair, not a different prior
    np.testing.assert_array_equal(prior.mean, 0.5)


def test_mgp_comes_back_from_the_cache_identical(small_tank, tmp_path):
    first = mgp(small_tank, cache=tmp_path)
    assert list((tmp_path / "prior").glob("*.npz"))
    second = mgp(small_tank, cache=tmp_path)
    np.testing.assert_array_equal(first.cov, second.cov)
    assert first.correction == second.correction


def test_identity_and_spd_have_exactly_the_mgp_trace(small_tank):
    reference = mgp(small_tank).trace
    eye = identity(small_tank)
    random = spd(small_tank, np.random.default_rng(0))
    assert eye.trace == pytest.approx(reference, rel=1e-9)
    assert random.trace == pytest.approx(reference, rel=1e-9)
    np.testing.assert_allclose(eye.cov, np.eye(small_tank.n_facets) * reference / small_tank.n_facets,
                               rtol=1e-15)


def test_spd_is_symmetric_positive_definite_with_real_correlations(small_tank):
    prior = spd(small_tank, np.random.default_rng(4), trace=100.0)
    eigenvalues = np.linalg.eigvalsh(prior.cov)
    assert np.array_equal(prior.cov, prior.cov.T)
    assert eigenvalues[0] > 0  # a Wishart draw with dof = F: positive definite almost surely
    assert prior.min_eigenvalue is None  # not computed: the eigendecomposition would cost more than the draw
    std = np.sqrt(np.diag(prior.cov))
    correlation = prior.cov / np.outer(std, std)
    off_diagonal = correlation[~np.eye(len(std), dtype=bool)]
    assert np.abs(off_diagonal).max() > 0.1  # real off-diagonal structure, not a diagonal in disguise
    assert abs(off_diagonal.mean()) < 0.01  # but no geometry: correlations average out


def test_spd_draws_come_from_the_generator(small_tank):
    a = spd(small_tank, np.random.default_rng(5), trace=1.0).cov
    b = spd(small_tank, np.random.default_rng(5), trace=1.0).cov
    c = spd(small_tank, np.random.default_rng(6), trace=1.0).cov
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_lbmatern_is_psd_with_the_requested_mean_variance_and_decaying_correlation(small_tank):
    prior = lbmatern(small_tank, eigenpairs=150)
    eigenvalues = np.linalg.eigvalsh(prior.cov)
    assert eigenvalues[0] >= -1e-12 * np.trace(prior.cov)
    assert np.trace(prior.cov) / small_tank.n_facets == pytest.approx(VARIANCE, rel=1e-12)
    # Correlation falls with geodesic distance like a Matérn: near pairs strongly, far pairs weakly.
    distances = facet_distances(small_tank)
    std = np.sqrt(np.diag(prior.cov))
    correlation = prior.cov / np.outer(std, std)
    near = (distances > 0) & (distances < 1.5)
    far = distances > 15
    print(f"lbmatern: mean correlation {correlation[near].mean():.2f} under 1.5 m, {correlation[far].mean():.3f}"
          " beyond 15 m")
    assert correlation[near].mean() > 0.8
    assert abs(correlation[far].mean()) < 0.1


def test_laplace_beltrami_eigenpairs_do_not_depend_on_what_arpack_computed_before():
    """ARPACK keeps its random start vector's seed between calls: without a fixed start vector the eigenfunctions
    of a degenerate cluster (the sphere's λ = 2, 6, 12) came out rotated differently after another eigsh call in the
    same process (and one run missed a member of the λ = 12 cluster). With it they are bit-identical."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla
    import trimesh

    from ipp.priors import laplace_beltrami
    from ipp.scenes import _scene

    sphere = trimesh.creation.icosphere(subdivisions=3)
    scene = _scene("sphere", sphere, np.ones(len(sphere.faces), bool), [[-2] * 3, [2] * 3])
    first = laplace_beltrami(scene, 9)
    spla.eigsh(sp.diags(np.arange(1.0, 200.0)), k=3)  # advances ARPACK's saved seed
    second = laplace_beltrami(scene, 9)
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])


def test_laplace_beltrami_eigenvalues_of_a_sphere():
    """Closed form: on the unit sphere λ = l(l + 1) with multiplicity 2l + 1."""
    import trimesh

    from ipp.priors import laplace_beltrami
    from ipp.scenes import _scene

    sphere = trimesh.creation.icosphere(subdivisions=4)
    scene = _scene("sphere", sphere, np.ones(len(sphere.faces), bool), [[-2] * 3, [2] * 3])
    eigenvalues, functions = laplace_beltrami(scene, 16)
    want = np.repeat([0.0, 2.0, 6.0, 12.0], [1, 3, 5, 7])
    np.testing.assert_allclose(eigenvalues, want, atol=0.02 * 12)
    assert functions.shape == (scene.n_facets, 16)


@pytest.mark.parametrize(("call", "message"), [
    (lambda s: mgp(s, lengthscale=0.0), "lengthscale=0.0, expected a positive number"),
    (lambda s: mgp(s, variance=-1.0), "variance=-1.0, expected a positive number"),
    (lambda s: identity(s, trace=-2.0), "trace=-2.0, expected a positive number"),
    (lambda s: spd(s, np.random.default_rng(0), trace=1.0, dof=0), "dof=0, expected a positive integer"),
])
def test_bad_prior_arguments(small_tank, call, message):
    with pytest.raises(ValueError, match=message):
        call(small_tank)


# -- identity / spd reuse the mGP prior's trace; cache keys on what an entry depends on (issue 12) ----------

def forbid(monkeypatch, *names):
    """Make each ``module.attribute`` raise when called: proof that a call path does not reach it."""
    import importlib

    for name in names:
        module, attribute = name.rsplit(".", 1)

        def fail(*args, _name=name, **kwargs):
            raise AssertionError(f"{_name} was called")

        monkeypatch.setattr(importlib.import_module(module), attribute, fail)


EXPENSIVE = ("ipp.priors.nearest_psd", "scipy.linalg.eigh", "numpy.linalg.eigh", "numpy.linalg.eigvalsh",
             "ipp.priors.facet_distances", "ipp.priors._mgp_entry")
"""No eigendecomposition, no geodesics, and not even a load of the F×F mGP entry."""


def test_identity_and_spd_after_an_mgp_prior_do_no_eigendecomposition(small_tank, tmp_path, monkeypatch):
    reference = mgp(small_tank, cache=tmp_path).trace
    forbid(monkeypatch, *EXPENSIVE)
    eye = identity(small_tank, cache=tmp_path)
    random = spd(small_tank, np.random.default_rng(0), cache=tmp_path)
    assert eye.trace == pytest.approx(reference, rel=1e-12)
    assert random.trace == pytest.approx(reference, rel=1e-12)
    assert random.min_eigenvalue is None


def test_a_trace_entry_lost_is_read_from_the_mgp_entry_without_a_repair(small_tank, tmp_path, monkeypatch):
    reference = mgp(small_tank, cache=tmp_path).trace
    for entry in (tmp_path / "prior-trace").glob("*.npz"):
        entry.unlink()
    forbid(monkeypatch, "ipp.priors.nearest_psd", "ipp.priors.facet_distances")
    assert mgp_trace(small_tank, cache=tmp_path) == reference
    assert list((tmp_path / "prior-trace").glob("*.npz"))  # stored again


def test_identity_and_spd_match_the_mgp_prior_of_their_own_hyperparameters(small_tank, tmp_path):
    variance, lengthscale = 2.5, 2.0
    reference = mgp(small_tank, variance, lengthscale, cache=tmp_path).trace
    default = mgp(small_tank, cache=tmp_path).trace
    assert abs(reference - default) > 0.1 * default  # another prior: the test below can tell them apart
    assert identity(small_tank, variance=variance, lengthscale=lengthscale, cache=tmp_path).trace == pytest.approx(
        reference, rel=1e-12)
    random = spd(small_tank, np.random.default_rng(1), variance=variance, lengthscale=lengthscale, cache=tmp_path)
    assert random.trace == pytest.approx(reference, rel=1e-12)


@pytest.mark.parametrize("overrides", [[], ["prior.variance=2.5", "prior.lengthscale=2.0"]],
                         ids=["conf defaults", "configured"])
def test_an_identity_or_spd_trial_after_an_mgp_trial_reuses_its_trace(small_tank, tmp_path, monkeypatch, overrides):
    """As a priors sweep runs them (``prior=mgp,identity,spd`` with the same ``prior.*`` overrides): the
    baselines get the trace of the mGP prior the mGP arm built, with no eigendecomposition, no geodesics."""
    from hydra import compose, initialize_config_module

    from ipp.sweep import _call, component, trial_streams

    def build(option):
        with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
            cfg = compose(config_name="config", overrides=[f"prior={option}", *overrides])
        return _call(component(cfg, "prior"), trial_streams(0, 0)["prior"], scene=small_tank, cache=str(tmp_path))

    reference = build("mgp").trace
    forbid(monkeypatch, *EXPENSIVE)
    assert build("identity").trace == pytest.approx(reference, rel=1e-12)
    assert build("spd").trace == pytest.approx(reference, rel=1e-12)
    monkeypatch.undo()
    variance, lengthscale = (2.5, 2.0) if overrides else (VARIANCE, LENGTHSCALE)
    assert reference == mgp(small_tank, variance, lengthscale, cache=tmp_path).trace


def test_mgp_is_keyed_on_geometry_not_on_the_mapped_mask(small_tank, tmp_path, monkeypatch):
    """Changing which facets are mapped reuses the prior (and the geodesics): no repair, no distances read."""
    from dataclasses import replace

    first = mgp(small_tank, cache=tmp_path)
    remapped = replace(small_tank, mapped=np.zeros(small_tank.n_facets, dtype=bool))
    assert remapped.key != small_tank.key and remapped.geometry_key == small_tank.geometry_key
    forbid(monkeypatch, "ipp.priors.nearest_psd", "ipp.priors.facet_distances")
    np.testing.assert_array_equal(mgp(remapped, cache=tmp_path).cov, first.cov)
    assert identity(remapped, cache=tmp_path).trace == pytest.approx(first.trace, rel=1e-12)


def test_another_hyperparameter_is_another_entry(small_tank, tmp_path, monkeypatch):
    mgp(small_tank, cache=tmp_path)
    forbid(monkeypatch, "ipp.priors.nearest_psd")
    mgp(small_tank, cache=tmp_path)  # a hit
    with pytest.raises(AssertionError, match="nearest_psd was called"):
        mgp(small_tank, lengthscale=LENGTHSCALE * (1 + 1e-12), cache=tmp_path)


@pytest.mark.parametrize(("call", "message"), [
    (lambda s: identity(s, variance=0.0), r"identity: variance=0.0, expected a positive number"),
    (lambda s: spd(s, np.random.default_rng(0), lengthscale=-1.0), r"spd: lengthscale=-1.0, expected a positive"),
    (lambda s: spd(s, np.random.default_rng(0), trace=1.0, variance=float("nan")), r"spd: variance=nan"),
    (lambda s: identity(s, trace=True), r"identity: trace=True, expected a positive number"),
])
def test_bad_baseline_hyperparameters(small_tank, call, message):
    with pytest.raises(ValueError, match=message):
        call(small_tank)



# -- the authors' random SPD (spd method="authors") and the Euclidean Matérn (issue 13) ----------------------

def test_spd_authors_is_their_construction_diagonally_dominant_with_the_exact_trace(small_tank):
    """``(U + Uᵀ)/2 + F·I``, U (F, F) uniform on [0, 1) from the generator, scaled to the trace: equal to that
    recipe rebuilt here from the same seed; strictly diagonally dominant, symmetric, Cholesky succeeds."""
    n, target = small_tank.n_facets, 123.0
    prior = spd(small_tank, np.random.default_rng(8), trace=target, method="authors")
    uniform = np.random.default_rng(8).uniform(0.0, 1.0, (n, n))
    reference = (uniform + uniform.T) / 2 + n * np.eye(n)
    reference *= target / np.trace(reference)
    np.testing.assert_allclose(prior.cov, reference, rtol=1e-13, atol=0)
    assert np.array_equal(prior.cov, prior.cov.T)
    assert prior.trace == pytest.approx(target, rel=1e-12)
    off = prior.cov - np.diag(np.diag(prior.cov))
    assert (np.diag(prior.cov) > np.abs(off).sum(axis=1)).all()  # strictly diagonally dominant
    np.linalg.cholesky(prior.cov)  # positive definite
    assert prior.min_eigenvalue is None and prior.correction == 0.0 and prior.name == "spd"


def test_spd_authors_off_diagonals_are_triangular_on_zero_to_one_times_the_scale(small_tank):
    """Each off-diagonal pair is s·(u + u')/2: on [0, s), mean s/2, variance s²/24 (the mean of two uniforms).
    With N = F(F−1)/2 pairs the sample mean is within 5 standard errors (s/√(24 N)) and the variance within
    5·√(2/N)·(relative; the triangular law's excess kurtosis −0.6 only narrows it)."""
    n, target = small_tank.n_facets, 50.0
    cov = spd(small_tank, np.random.default_rng(9), trace=target, method="authors").cov
    # The scale is s = target / (F² + Σ u_ii) with Σ u_ii ∈ [0, F): known to within a factor 1 + 1/F.
    upper = cov[np.triu_indices(n, 1)]
    s_low, s_high = target / (n * n + n), target / (n * n)
    assert upper.min() >= 0 and upper.max() < s_high
    pairs = len(upper)
    mean = upper.mean()
    assert 0.5 * s_low - 5 * s_high / np.sqrt(24 * pairs) < mean < 0.5 * s_high + 5 * s_high / np.sqrt(24 * pairs)
    normalised = upper / (2 * mean)  # ≈ (u + u')/2 on [0, 1) with mean 1/2
    assert abs(normalised.var() * 24 - 1) < 5 * np.sqrt(2 / pairs) + 2e-3  # + the scale's 1/F uncertainty
    print(f"spd authors: F={n}, off-diagonal mean {mean:.3e} (0.5·s ∈ [{0.5 * s_low:.3e}, {0.5 * s_high:.3e}]), "
          f"diagonal mean {np.diag(cov).mean():.4f}")


def test_spd_authors_is_deterministic_per_generator(small_tank):
    a = spd(small_tank, np.random.default_rng(5), trace=1.0, method="authors").cov
    b = spd(small_tank, np.random.default_rng(5), trace=1.0, method="authors").cov
    c = spd(small_tank, np.random.default_rng(6), trace=1.0, method="authors").cov
    wishart = spd(small_tank, np.random.default_rng(5), trace=1.0).cov
    assert np.array_equal(a, b) and not np.allclose(a, c) and not np.allclose(a, wishart)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"method": "uniform"}, r"^spd: method='uniform', expected one of wishart, authors$"),
    ({"method": None}, r"^spd: method=None, expected one of wishart, authors$"),
    ({"method": "authors", "dof": 10}, r"^spd: dof=10 with method='authors', expected dof=None"),
])
def test_spd_bad_method(small_tank, kwargs, message):
    with pytest.raises(ValueError, match=message):
        spd(small_tank, np.random.default_rng(0), trace=1.0, **kwargs)


def naive_euclidean_matern(scene, variance, lengthscale):
    """Eq. 1 on straight-line distances, pair by pair with math (independent of scipy and matern32)."""
    import math

    centers = [tuple(float(v) for v in row) for row in scene.centers]
    n = len(centers)
    cov = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            r = math.sqrt(3) * math.dist(centers[i], centers[j]) / lengthscale
            cov[i, j] = variance * (1 + r) * math.exp(-r)
    return cov


def test_matern_euclidean_is_the_naive_kernel_and_psd(tmp_path):
    from ipp.priors import matern_euclidean
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=100)
    prior = matern_euclidean(scene, 1.5, 2.0, mean=0.3, cache=tmp_path)
    np.testing.assert_allclose(prior.cov, naive_euclidean_matern(scene, 1.5, 2.0), rtol=1e-12, atol=1e-15)
    assert np.array_equal(prior.cov, prior.cov.T)
    assert prior.trace == pytest.approx(1.5 * scene.n_facets, rel=1e-14)
    np.testing.assert_array_equal(prior.mean, 0.3)
    np.linalg.cholesky(prior.cov + 1e-10 * np.eye(scene.n_facets))  # PSD (up to a tiny jitter)
    assert prior.min_eigenvalue == pytest.approx(np.linalg.eigvalsh(prior.cov)[0], abs=1e-10)
    assert prior.min_eigenvalue > -1e-10 and prior.correction == 0.0 and prior.name == "matern_euclidean"
    # The min eigenvalue comes back from its scalar cache entry: no second eigendecomposition.
    assert list((tmp_path / "prior-min-eig").glob("*.npz"))


def test_matern_euclidean_reads_its_min_eigenvalue_from_the_cache(small_tank, tmp_path, monkeypatch):
    from ipp.priors import matern_euclidean

    first = matern_euclidean(small_tank, cache=tmp_path)
    forbid(monkeypatch, "scipy.linalg.eigvalsh")
    second = matern_euclidean(small_tank, cache=tmp_path)
    assert second.min_eigenvalue == first.min_eigenvalue
    np.testing.assert_array_equal(first.cov, second.cov)


def test_matern_euclidean_differs_from_mgp_across_the_tank(small_tank):
    """Facets on opposite sides of the wall are 2r = 12 m apart in a straight line but ≈ πr ≈ 19 m along the
    surface: the Euclidean prior correlates them ~10× more than the geodesic one; neighbours agree."""
    from ipp.priors import matern_euclidean

    euclid, geodesic = matern_euclidean(small_tank), mgp(small_tank)
    centers = small_tank.centers
    side = np.flatnonzero((np.abs(small_tank.normals[:, 2]) < 0.1) & (np.abs(centers[:, 2] - 10) < 2))
    azimuth = np.arctan2(centers[side, 1], centers[side, 0])
    gap = np.abs(np.angle(np.exp(1j * (azimuth[:, None] - azimuth[None, :]))))
    i, j = np.nonzero(gap > np.radians(170))
    assert len(i) > 10
    a, b = side[i], side[j]
    ratio = euclid.cov[a, b] / geodesic.cov[a, b]
    print(f"opposite sides: {len(a)} pairs, Euclidean/geodesic covariance median {np.median(ratio):.1f}")
    assert np.median(ratio) > 5
    near = (np.linalg.norm(centers[:, None] - centers[None, :], axis=2) < 1.5) & ~np.eye(len(centers), dtype=bool)
    relative = np.abs(euclid.cov[near] / geodesic.cov[near] - 1)
    print(f"neighbours under 1.5 m: {near.sum()} pairs, relative difference median {np.median(relative):.3f}")
    assert np.median(relative) < 0.02 and relative.max() < 0.1  # chords ≈ arcs (+ the mGP's small repair)


def test_matern_euclidean_bad_hyperparameters(small_tank):
    from ipp.priors import matern_euclidean

    with pytest.raises(ValueError, match=r"^matern_euclidean: lengthscale=0.0, expected a positive number$"):
        matern_euclidean(small_tank, lengthscale=0.0)


@pytest.mark.parametrize(("option", "overrides"), [("spd", ["prior.method=authors"]), ("matern_euclidean", [])])
def test_the_new_prior_options_build_from_the_conf(small_tank, tmp_path, option, overrides):
    from hydra import compose, initialize_config_module

    from ipp.sweep import _call, component, trial_streams

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"prior={option}", *overrides])
    prior = _call(component(cfg, "prior"), trial_streams(0, 0)["prior"], scene=small_tank, cache=str(tmp_path))
    assert prior.cov.shape == (small_tank.n_facets,) * 2
    if option == "spd":  # the authors' recipe: a diagonal of ≈ Tr/F and tiny positive off-diagonals
        assert (prior.cov >= 0).all() and np.diag(prior.cov).min() > 100 * prior.cov[0, 1:].max()


def test_geodesic_method_reaches_the_mgp_prior(small_tank, tmp_path):
    """``geodesic.method=heat`` builds prior=mgp on heat-method distances (a config key that changed nothing
    would be silently wrong): equal to mgp(geodesic_method="heat"), different from the exact prior, and the
    two are cached under different keys."""
    from hydra import compose, initialize_config_module

    from ipp.priors import mgp
    from ipp.sweep import _call, component, trial_streams

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=["prior=mgp", "geodesic.method=heat"])
    heat = _call(component(cfg, "prior"), trial_streams(0, 0)["prior"], scene=small_tank, cache=str(tmp_path))
    exact = mgp(small_tank, geodesic_method="exact", cache=tmp_path)
    np.testing.assert_array_equal(heat.cov, mgp(small_tank, geodesic_method="heat", cache=tmp_path).cov)
    assert np.abs(heat.cov - exact.cov).max() > 1e-3  # heat's d_g is off by ~1 % on average (README)
    np.testing.assert_allclose(heat.cov, exact.cov, atol=0.2)  # but it is the same kernel on the same mesh
    with pytest.raises(ValueError, match=r"geodesic.method='fast', expected one of exact, heat, auto"):
        mgp(small_tank, geodesic_method="fast", cache=tmp_path)


@pytest.mark.parametrize("option", ["identity", "spd"])
def test_geodesic_method_reaches_the_baselines_target_trace(small_tank, tmp_path, option):
    """Issue 24 item 5: with ``geodesic.method=heat`` prior=identity / spd match the trace of the repaired Matérn of
    the heat method's distances (built here from the distances, to 1e-12 relative), not the exact one's: on this
    388-facet tank at the default l the exact kernel needs no repair (trace F·σ_f²) and the heat one does (+0.1 %)."""
    from hydra import compose, initialize_config_module

    from ipp.sweep import _call, component, trial_streams

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = compose(config_name="config", overrides=[f"prior={option}", "geodesic.method=heat"])
    prior = _call(component(cfg, "prior"), trial_streams(0, 0)["prior"], scene=small_tank, cache=str(tmp_path))
    heat = np.trace(nearest_psd(matern32(facet_distances(small_tank, cache=tmp_path, method="heat")))[0])
    exact = np.trace(nearest_psd(matern32(facet_distances(small_tank, cache=tmp_path, method="exact")))[0])
    assert prior.trace == pytest.approx(heat, rel=1e-12)
    assert abs(heat / exact - 1) > 1e-4
    assert mgp_trace(small_tank, cache=tmp_path, geodesic_method="heat") == pytest.approx(heat, rel=1e-12)
    with pytest.raises(ValueError, match=r"geodesic.method='fast', expected one of exact, heat, auto"):
        identity(small_tank, cache=tmp_path, geodesic_method="fast")
