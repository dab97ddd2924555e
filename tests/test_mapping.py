"""GaussianMap fusion (paper Eq. 3–4) against independent batch references (Eq. 2, information form)."""

import numpy as np
import pytest
import scipy.linalg as sla

from ipp.map.dense import GaussianMap, InformationGain
from ipp.priors import matern32, nearest_psd


def random_prior(rng, n=40):
    """A well-conditioned random SPD covariance (n, n) and mean (n,)."""
    factor = rng.standard_normal((n, n))
    return rng.uniform(0, 1, n), factor @ factor.T / n + 0.1 * np.eye(n)


def random_measurements(rng, n, m=25):
    """m measurements of random facets (with repeats), noise variances in [0.01, 0.05]."""
    facets = rng.integers(0, n, m)
    facets[-3:] = facets[:3]  # guarantee repeated facets
    return facets, rng.normal(0.5, 0.3, m), rng.uniform(0.01, 0.05, m)


def gp_regression(mean, cov, facets, values, noise_var):
    """Paper Eq. 2 written out: test points = all facets, training points = the measured facets."""
    k_star_x = cov[:, facets]
    gram = cov[np.ix_(facets, facets)] + np.diag(noise_var)
    post_mean = mean + k_star_x @ np.linalg.solve(gram, values - mean[facets])
    post_cov = cov - k_star_x @ np.linalg.solve(gram, k_star_x.T)
    return post_mean, post_cov


def information_form(mean, cov, facets, values, noise_var):
    """Independent oracle: P⁺ = (P⁻¹ + Hᵀ R⁻¹ H)⁻¹, μ⁺ = P⁺ (P⁻¹ μ + Hᵀ R⁻¹ y)."""
    n = len(mean)
    selection = np.zeros((len(facets), n))
    selection[np.arange(len(facets)), facets] = 1.0
    precision = np.linalg.inv(cov) + selection.T @ np.diag(1 / noise_var) @ selection
    post_cov = np.linalg.inv(precision)
    post_mean = post_cov @ (np.linalg.solve(cov, mean) + selection.T @ (values / noise_var))
    return post_mean, post_cov


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("oracle", [gp_regression, information_form])
@pytest.mark.parametrize("n", [40, 300])  # 300: the in-place mirror crosses two 256-row blocks
@pytest.mark.parametrize("carry_q", [False, True], ids=["P", "P and P W P"])  # True: the rank-2m path too
def test_fusion_equals_batch_posterior(seed, oracle, n, carry_q):
    rng = np.random.default_rng(seed)
    mean, cov = random_prior(rng, n=n)
    facets, values, noise = random_measurements(rng, len(mean))
    gmap = GaussianMap(mean, cov)
    if carry_q:
        gmap.cov_squared  # noqa: B018  (formed, so fusion updates it alongside P)
    gmap.fuse(facets, values, noise)
    want_mean, want_cov = oracle(mean, cov, facets, values, noise)
    np.testing.assert_allclose(gmap.mean, want_mean, rtol=0, atol=1e-8)
    np.testing.assert_allclose(gmap.cov, want_cov, rtol=0, atol=1e-8)


def test_two_fusions_equal_one_fusion_of_both():
    rng = np.random.default_rng(7)
    mean, cov = random_prior(rng)
    first = random_measurements(rng, len(mean))
    second = random_measurements(rng, len(mean))
    sequential = GaussianMap(mean, cov)
    sequential.fuse(*first)
    sequential.fuse(*second)
    joint = GaussianMap(mean, cov)
    joint.fuse(*(np.concatenate(parts) for parts in zip(first, second, strict=True)))
    np.testing.assert_allclose(sequential.mean, joint.mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sequential.cov, joint.cov, rtol=0, atol=1e-10)


def test_covariance_only_update_matches_full_fusion():
    rng = np.random.default_rng(3)
    mean, cov = random_prior(rng)
    facets, values, noise = random_measurements(rng, len(mean))
    full, covariance_only = GaussianMap(mean, cov), GaussianMap(mean, cov)
    full.fuse(facets, values, noise)
    covariance_only.fuse_covariance(facets, noise)
    np.testing.assert_array_equal(full.cov, covariance_only.cov)
    np.testing.assert_array_equal(covariance_only.mean, mean)


def test_hundreds_of_fusions_keep_covariance_symmetric_psd_and_variances_non_increasing():
    """300 fusions of 30-facet measurements into a geodesic-like Matérn prior of 300 facets."""
    rng = np.random.default_rng(11)
    points = rng.uniform(0, 20, (300, 2))
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    cov, _, _ = nearest_psd(matern32(distances))
    gmap = GaussianMap(np.full(300, 0.5), cov)
    worst_increase = 0.0
    for _ in range(300):
        before = gmap.variance
        facets = rng.choice(300, 30, replace=False)
        gmap.fuse(facets, rng.uniform(0, 1, 30), rng.uniform(0.0165, 0.04, 30))
        worst_increase = max(worst_increase, float((gmap.variance - before).max()))
    assert worst_increase <= 1e-12, worst_increase
    assert np.array_equal(gmap.cov, gmap.cov.T)
    min_eig = np.linalg.eigvalsh(gmap.cov)[0]
    assert min_eig >= -1e-9 * np.trace(gmap.cov), min_eig


def test_metrics_count_only_mapped_facets():
    mean = np.array([0.0, 1.0, 2.0, 3.0])
    cov = np.diag([1.0, 2.0, 3.0, 4.0])
    gmap = GaussianMap(mean, cov, mapped=np.array([True, True, False, True]))
    truth = np.array([1.0, 1.0, 0.0, 5.0])
    assert gmap.trace() == pytest.approx(7.0, abs=1e-15)
    assert gmap.rmse(truth) == pytest.approx(np.sqrt((1 + 0 + 4) / 3), abs=1e-15)
    variances = np.array([1.0, 2.0, 4.0])
    errors = np.array([1.0, 0.0, 2.0])
    want = np.mean(0.5 * np.log(2 * np.pi * variances) + 0.5 * errors**2 / variances)
    assert gmap.nll(truth) == pytest.approx(want, abs=1e-14)


def test_copy_is_independent():
    gmap = GaussianMap(np.zeros(3), np.eye(3))
    clone = gmap.copy()
    clone.fuse([0], [1.0], [0.1])
    assert gmap.cov[0, 0] == 1.0 and gmap.mean[0] == 0.0


@pytest.mark.parametrize(("facets", "values", "noise", "message"), [
    ([0, 5], [1.0, 2.0], 0.1, "facet index 5 out of range, expected 0..2"),
    ([0, 1], [1.0], 0.1, "1 values for 2 facets"),
    ([0], [1.0], 0.0, "noise variances must be positive"),
    ([0], [np.nan], 0.1, "values must be finite"),
])
def test_bad_fusion_input(facets, values, noise, message):
    with pytest.raises(ValueError, match=message):
        GaussianMap(np.zeros(3), np.eye(3)).fuse(facets, values, noise)


def sequential_kalman_gain(cov, mapped, facets, noise_var):
    """The authors' method, naively: one full Eq. 4 update per reading, the trace drop over mapped facets."""
    posterior = cov.copy()
    for facet, noise in zip(facets, noise_var, strict=True):
        column = posterior[:, facet].copy()
        posterior -= np.outer(column, column) / (column[facet] + noise)
    return np.trace(cov[np.ix_(mapped, mapped)]) - np.trace(posterior[np.ix_(mapped, mapped)])


@pytest.mark.parametrize("seed", range(6))
def test_fast_information_gain_equals_sequential_kalman(seed):
    from ipp.map.dense import InformationGain

    rng = np.random.default_rng(seed)
    mean, cov = random_prior(rng, n=60)
    mapped = rng.uniform(size=60) < 0.8
    facets, _, noise = random_measurements(rng, 60, m=40)  # with repeated facets
    gain = InformationGain(GaussianMap(mean, cov, mapped))(facets, noise)
    want = sequential_kalman_gain(cov, mapped, facets, noise)
    assert gain == pytest.approx(want, rel=1e-9)
    after = GaussianMap(mean, cov, mapped)
    after.fuse_covariance(facets, noise)
    assert gain == pytest.approx(GaussianMap(mean, cov, mapped).trace() - after.trace(), rel=1e-9)


def test_merge_repeats_adds_precisions():
    from ipp.map.dense import merge_repeats

    facets, variances = merge_repeats([3, 1, 3, 3], [0.1, 0.2, 0.2, 0.4])
    np.testing.assert_array_equal(facets, [1, 3])
    np.testing.assert_allclose(variances, [0.2, 1 / (10 + 5 + 2.5)], rtol=1e-15)


def test_information_gain_of_nothing_is_zero():
    from ipp.map.dense import InformationGain

    assert InformationGain(GaussianMap(np.zeros(3), np.eye(3)))([], []) == 0.0


def test_information_gain_reuses_its_buffers_without_mixing_candidates():
    """Candidates of shrinking and growing size through one instance's reused gather buffers give exactly
    what a fresh instance gives each of them."""
    from ipp.map.dense import InformationGain

    rng = np.random.default_rng(3)
    mean, cov = random_prior(rng, n=80)
    gmap = GaussianMap(mean, cov, rng.uniform(size=80) < 0.8)
    candidates = [random_measurements(rng, 80, m=m)[::2] for m in (60, 7, 1, 45, 60)]
    shared = InformationGain(gmap)
    assert [shared(f, r) for f, r in candidates] == [InformationGain(gmap)(f, r) for f, r in candidates]


def test_rfp_layout_is_lapacks():
    """The packed layout the gain gathers into, against LAPACK's own conversion (dtrttf) of a matrix whose
    entries are their flat positions, for even and odd sizes; and where the diagonal lands."""
    from scipy.linalg.lapack import dtrttf

    from ipp.map.dense import rfp_diagonal, rfp_layout

    for n in range(1, 42):
        positions = np.arange(n * n, dtype=np.float64).reshape(n, n)
        want = dtrttf(np.asfortranarray(positions), transr="N", uplo="L")[0].astype(np.int64)
        rows, cols = rfp_layout(n)
        np.testing.assert_array_equal(rows * n + cols, want)
        np.testing.assert_array_equal(want[rfp_diagonal(n)], np.arange(n) * (n + 1))


@pytest.mark.parametrize("facet", [-1, 3])
def test_information_gain_rejects_a_facet_outside_the_map(facet):
    from ipp.map.dense import InformationGain

    with pytest.raises(IndexError, match=rf"facet index {facet} out of range, expected 0\.\.2"):
        InformationGain(GaussianMap(np.zeros(3), np.eye(3)))([0, facet], [0.1, 0.1])


@pytest.mark.parametrize("n", [40, 600])  # 600: the in-place mirror crosses several 256-row blocks
def test_cov_squared_is_kept_equal_to_P_W_P_through_fusions(n):
    """The incremental rank-2m update of Q = P W P (GaussianMap._downdate) against forming it afresh."""
    rng = np.random.default_rng(n)
    mean, cov = random_prior(rng, n=n)
    mapped = rng.uniform(size=n) < 0.7
    gmap = GaussianMap(mean, cov, mapped)
    np.testing.assert_allclose(gmap.cov_squared, cov[:, mapped] @ cov[:, mapped].T, rtol=0, atol=1e-12 * n)
    for step in range(12):
        facets, values, noise = random_measurements(rng, n, m=30)
        if step % 2:
            gmap.fuse(facets, values, noise)
        else:
            gmap.fuse_covariance(facets, noise)
        fresh = gmap.cov[:, mapped] @ gmap.cov[:, mapped].T
        scale = np.abs(fresh).max()
        assert np.abs(gmap.cov_squared - fresh).max() <= 1e-11 * scale
        np.testing.assert_array_equal(gmap.cov, gmap.cov.T)  # mirrored, not merely close
        np.testing.assert_array_equal(gmap.cov_squared, gmap.cov_squared.T)


def test_fast_gain_on_a_fused_map_equals_sequential_kalman():
    """The gain read from the incrementally maintained Q, after several fusions, against the naive loop."""
    from ipp.map.dense import InformationGain

    rng = np.random.default_rng(11)
    mean, cov = random_prior(rng, n=300)
    mapped = rng.uniform(size=300) < 0.8
    gmap = GaussianMap(mean, cov, mapped)
    gmap.cov_squared  # noqa: B018
    for _ in range(5):
        gmap.fuse(*random_measurements(rng, 300, m=30))
    facets, _, noise = random_measurements(rng, 300, m=60)
    want = sequential_kalman_gain(gmap.cov, mapped, facets, noise)
    assert InformationGain(gmap)(facets, noise) == pytest.approx(want, rel=1e-9)


def test_copy_carries_an_independent_cov_squared():
    rng = np.random.default_rng(5)
    mean, cov = random_prior(rng, n=50)
    gmap = GaussianMap(mean, cov)
    before = gmap.cov_squared.copy()
    twin = gmap.copy()
    twin.fuse_covariance(*random_measurements(rng, 50)[::2])
    np.testing.assert_array_equal(gmap.cov_squared, before)
    assert not np.allclose(twin.cov_squared, before)


def test_symmetric_product_in_row_blocks_equals_the_dense_update():
    """The rank-2m update of Q in blocks of SYR2K_ROWS rows (m = 600 > 256: three blocks) against numpy."""
    from ipp.map.dense import _mirror_upper, _subtract_symmetric_product

    rng = np.random.default_rng(2)
    _, matrix = random_prior(rng, n=300)
    a, b = rng.standard_normal((600, 300)), rng.standard_normal((600, 300))
    want = matrix - (a.T @ b + b.T @ a)
    _subtract_symmetric_product(matrix, a, b)
    _mirror_upper(matrix)
    np.testing.assert_allclose(matrix, want, rtol=0, atol=1e-11 * np.abs(want).max())


@pytest.mark.slow  # CI time; python -m pytest -m slow runs it
def test_large_rank_update_does_not_crash_blas():
    """Regression: one dsyr2k call with 800 rows on a 12,000-facet matrix segfaulted (OpenBLAS 0.3.31),
    killing 16k-facet missions at their first fusion after a replan; the blocked update must survive it."""
    from threadpoolctl import threadpool_limits

    from ipp.map.dense import _subtract_symmetric_product

    matrix = np.zeros((12000, 12000))
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((800, 12000)), rng.standard_normal((800, 12000))
    with threadpool_limits(1):
        _subtract_symmetric_product(matrix, a, b)
    want = -(a[:, 0] @ b + b[:, 0] @ a)  # row 0 lies wholly in the upper triangle the update writes
    np.testing.assert_allclose(matrix[0], want, rtol=0, atol=1e-9 * np.abs(want).max())


# -- any covariance layout or dtype gives the map of a C-ordered float64 copy (issue 12, item 2) ----------

def _layouts(cov: np.ndarray) -> dict[str, np.ndarray]:
    """The same symmetric matrix (n, n) in the layouts and dtypes an API user may hand over."""
    n = len(cov)
    bigger = np.zeros((n + 7, n + 5))
    bigger[3:3 + n, 2:2 + n] = cov
    strided = np.zeros((2 * n, 3 * n))
    strided[::2, ::3] = cov
    lapack = np.asfortranarray(cov)
    return {
        "fortran": np.asfortranarray(cov),
        "transposed": np.ascontiguousarray(cov).T,  # K.T of a C array: Fortran-ordered
        "slice of a bigger array": bigger[3:3 + n, 2:2 + n],  # neither C- nor F-contiguous
        "strided view": strided[::2, ::3],
        "reversed view": cov[::-1, ::-1],  # negative strides: another (permuted) symmetric matrix
        "float32": cov.astype(np.float32),
        "int": np.rint(cov * 1000).astype(np.int64),  # still SPD: rounding moves eigenvalues by <= n/2 < 2000
        "read-only": np.frombuffer(cov.tobytes(), dtype=np.float64).reshape(n, n),
        "LAPACK output": sla.cho_solve(sla.cho_factor(lapack), lapack @ lapack),  # = P, Fortran-ordered
    }


def _map_results(mean, cov, mapped, measurements, candidate):
    """Everything fusion touches: mean, P and P W P after fuse and fuse_covariance, and the fast gain."""
    gmap = GaussianMap(mean, cov, mapped)
    squared_before = gmap.cov_squared.copy()
    gain_before = InformationGain(gmap)(*candidate)
    facets, values, noise = measurements
    gmap.fuse(facets, values, noise)
    covariance_only = GaussianMap(mean, cov, mapped)
    covariance_only.cov_squared  # noqa: B018  (carried through the update)
    covariance_only.fuse_covariance(facets, noise)
    return {"mean": gmap.mean, "cov": gmap.cov, "cov_squared before": squared_before,
            "cov_squared after": gmap.cov_squared, "gain before": gain_before,
            "gain after": InformationGain(gmap)(*candidate), "fuse_covariance cov": covariance_only.cov,
            "fuse_covariance cov_squared": covariance_only.cov_squared}


@pytest.mark.parametrize("layout", list(_layouts(np.eye(2))))
@pytest.mark.parametrize("n", [40, 300])  # 300: BLAS and the mirror cross 256-row blocks
def test_any_covariance_layout_gives_the_map_of_a_c_ordered_float64_copy(layout, n):
    rng = np.random.default_rng(n)
    mean, _ = random_prior(rng, n=n)
    factor = rng.standard_normal((n, n))
    base = factor @ factor.T / n + 2.0 * np.eye(n)
    base = 0.5 * (base + base.T)  # exactly symmetric, as every prior is
    given = _layouts(base)[layout]
    reference_cov = np.array(given, dtype=np.float64, order="C")  # what the map must behave like
    assert not np.shares_memory(reference_cov, given)
    mapped = rng.uniform(size=n) < 0.8
    measurements = random_measurements(rng, n, m=30)
    candidate = random_measurements(rng, n, m=20)[::2]
    untouched = np.array(given, copy=True)
    got = _map_results(mean[::-1][::-1], given, mapped, measurements, candidate)  # mean a view too
    want = _map_results(np.ascontiguousarray(mean), reference_cov, mapped, measurements, candidate)
    for name, value in want.items():
        np.testing.assert_allclose(got[name], value, rtol=1e-12, atol=1e-12 * np.abs(value).max(),
                                   err_msg=f"{layout}: {name}")
    np.testing.assert_array_equal(given, untouched)  # the caller's array is never written
    # and the map is right, not merely equal to itself: the batch GP posterior (Eq. 2) of the same input
    want_mean, want_cov = gp_regression(mean, reference_cov, *measurements)
    np.testing.assert_allclose(got["mean"], want_mean, rtol=0, atol=1e-8)
    np.testing.assert_allclose(got["cov"], want_cov, rtol=0, atol=1e-8)
    assert got["fuse_covariance cov"].flags.c_contiguous


def test_fusion_through_a_fortran_covariance_changes_the_map():
    """The issue's reproduction: a Fortran-ordered P used to leave cov unchanged and cov_squared garbage."""
    rng = np.random.default_rng(0)
    mean, cov = random_prior(rng)
    gmap = GaussianMap(mean, np.asfortranarray(cov))
    gmap.fuse_covariance([0, 1, 2], [0.01, 0.01, 0.01])
    assert gmap.cov[0, 0] < 0.5 * cov[0, 0]
    want = gmap.cov @ gmap.cov  # every facet mapped: W = I
    np.testing.assert_allclose(gmap.cov_squared, want, rtol=0, atol=1e-12 * np.abs(want).max())


@pytest.mark.parametrize(("mean", "cov", "message"), [
    (np.zeros(2), np.eye(2) * (1 + 0j), r"cov has dtype complex128, expected real numbers"),
    (np.zeros(2), np.array([["1", "0"], ["0", "1"]]), r"cov has dtype <U1, expected real numbers"),
    (np.zeros(2), np.eye(2, dtype=bool), r"cov has dtype bool, expected real numbers"),
    (np.zeros(2), np.ones(4), r"cov has shape \(4,\), expected 2 dimension"),
    (np.zeros(3), np.eye(2), r"cov has shape \(2, 2\), expected \(3, 3\) for 3 facets"),
    (np.zeros(2), np.array([[1.0, np.nan], [np.nan, 1.0]]), r"cov has NaN/inf entries"),
    (np.array([0.0, np.inf]), np.eye(2), r"mean has NaN/inf entries"),
    (np.zeros((2, 1)), np.eye(2), r"mean has shape \(2, 1\), expected 1 dimension"),
    (np.zeros(2), np.array([[1.0, 0.5], [0.0, 1.0]]), r"cov is not symmetric \(max \|P - P\^T\| = 0.5"),
])
def test_bad_map_input_is_named(mean, cov, message):
    with pytest.raises(ValueError, match=message):
        GaussianMap(mean, cov)


def test_mapped_mask_must_have_one_entry_per_facet():
    with pytest.raises(ValueError, match=r"mapped has 2 entries, expected one per facet \(3\)"):
        GaussianMap(np.zeros(3), np.eye(3), mapped=[True, False])


@pytest.mark.parametrize("bad", ["fortran", "float32", "read-only", "strided"])
def test_blas_helpers_refuse_a_target_they_would_update_a_copy_of(bad):
    """The rank-k helpers write into the matrix only if BLAS can: any other target is an error, never a
    silently lost update (also for a caller that swaps ``GaussianMap.cov`` after construction)."""
    from ipp.map.dense import _gram, _subtract_symmetric_product

    rng = np.random.default_rng(1)
    good = np.eye(6)
    target = {"fortran": np.asfortranarray(good), "float32": good.astype(np.float32),
              "read-only": np.frombuffer(good.tobytes()).reshape(6, 6),
              "strided": np.zeros((12, 6))[::2]}[bad]
    a, b = rng.standard_normal((3, 6)), rng.standard_normal((3, 6))
    with pytest.raises(ValueError, match=r"expected a square, writeable, C-contiguous float64 matrix"):
        _subtract_symmetric_product(target, a, b)
    with pytest.raises(ValueError, match=r"expected a square, writeable, C-contiguous float64 matrix"):
        _gram(a.T, out=target)
    gmap = GaussianMap(np.zeros(6), good)
    gmap.cov = target
    with pytest.raises(ValueError, match=r"GaussianMap.cov: .*BLAS would update a copy"):
        gmap.fuse_covariance([0], [0.1])


def test_blas_helpers_check_that_blas_really_wrote_in_place(monkeypatch):
    """Should scipy's wrapper ever hand back a copy for a target it accepted, the helpers say so."""
    import ipp.map.dense as mapping

    real = mapping.dsyr2k
    monkeypatch.setattr(mapping, "dsyr2k", lambda *args, **kwargs: real(*args, **kwargs).copy(order="F"))
    with pytest.raises(RuntimeError, match=r"dsyr2k wrote its result to a copy"):
        mapping._subtract_symmetric_product(np.eye(4), np.ones((2, 4)), np.ones((2, 4)))
    real_syrk = mapping.dsyrk
    monkeypatch.setattr(mapping, "dsyrk", lambda *args, **kwargs: real_syrk(*args, **kwargs).copy(order="F"))
    with pytest.raises(RuntimeError, match=r"dsyrk wrote its result to a copy"):
        GaussianMap(np.zeros(4), np.eye(4)).fuse_covariance([0], [0.1])
