"""map=lowrank (issue 14) against the dense map: fusion (Eq. 3–4), the information gain (Eq. 5), the metrics,
its priors in their bases, the rank rule, the planning proxy, and whole missions at full rank.

References are independent: P = Φ C Φᵀ formed densely here and run through :class:`GaussianMap` (itself
tested against batch references in test_mapping.py), brute-force Tr(P⁻) − Tr(P⁺), the dense priors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ipp import priors
from ipp.map import MapSettings, build_prior, from_prior
from ipp.map.dense import GaussianMap, InformationGain, check_dense_size
from ipp.map.lowrank import LowRankMap, rank_rule
from ipp.map.proxy import patch_labels, patch_rows

TIGHT = 1e-10  # relative: both backends are exact algebra; what is left is round-off of O(F K) sums


def _problem(seed: int, facets: int = 150, rank: int = 40):
    rng = np.random.default_rng(seed)
    basis = rng.standard_normal((facets, rank))
    root = rng.standard_normal((rank, rank)) / np.sqrt(rank)
    coef = root @ root.T
    mean = rng.uniform(size=facets)
    mapped = rng.uniform(size=facets) < 0.8
    dense = basis @ coef @ basis.T
    return rng, basis, coef, mean, mapped, 0.5 * (dense + dense.T)


def _close(a, b, rel=TIGHT):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.max(np.abs(a - b)) <= rel * max(np.max(np.abs(b)), 1.0), np.max(np.abs(a - b))


@pytest.mark.parametrize("readings", [7, 40, 95])  # fewer, as many as and more readings than the rank (K = 40)
def test_fusion_equals_the_dense_map_with_P_formed(readings):
    rng, basis, coef, mean, mapped, cov = _problem(readings)
    dense, low = GaussianMap(mean, cov, mapped), LowRankMap(mean, basis, coef, mapped)
    truth = rng.uniform(size=len(mean))
    for _ in range(3):
        facets = rng.integers(0, len(mean), readings)  # repeats included
        noise = rng.uniform(0.01, 0.3, readings)
        values = truth[facets] + rng.normal(0, 0.1, readings)
        dense.fuse(facets, values, noise)
        low.fuse(facets, values, noise)
        _close(low.mean, dense.mean)
        _close(low.variance, dense.variance)
        _close(low.coef, _coef_of(dense.cov, basis))
        assert low.trace() == pytest.approx(dense.trace(), rel=TIGHT)
        assert low.trace_all() == pytest.approx(dense.trace_all(), rel=TIGHT)
        assert low.rmse(truth) == pytest.approx(dense.rmse(truth), rel=TIGHT)
        assert low.nll(truth) == pytest.approx(dense.nll(truth), rel=1e-9)
    covariance_only = LowRankMap(mean, basis, coef, mapped)
    twin = covariance_only.copy()
    covariance_only.fuse_covariance(facets, noise)
    np.testing.assert_array_equal(covariance_only.mean, mean)  # the mean is not touched
    twin.fuse(facets, values, noise)
    _close(covariance_only.variance, twin.variance)


def _coef_of(cov: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """C with Φ C Φᵀ = cov for a full-column-rank Φ: Φ⁺ cov Φ⁺ᵀ."""
    pseudo = np.linalg.pinv(basis)
    return pseudo @ cov @ pseudo.T


@pytest.mark.parametrize("readings", [5, 39, 40, 120])  # both branches of LowRankGain (K = 40)
def test_gain_equals_dense_gain_and_brute_force(readings):
    rng, basis, coef, mean, mapped, cov = _problem(100 + readings)
    low = LowRankMap(mean, basis, coef, mapped)
    low.fuse(rng.integers(0, 150, 30), rng.uniform(size=30), 0.1)  # not the prior: R is a general matrix
    cov = basis @ low.coef @ basis.T
    cov = 0.5 * (cov + cov.T)
    facets = rng.integers(0, 150, readings)
    noise = rng.uniform(0.01, 0.3, readings)
    before = GaussianMap(low.mean, cov, mapped)
    after = before.copy()
    after.fuse_covariance(facets, noise)
    brute = before.trace() - after.trace()
    gain = low.information_gain()(facets, noise)
    assert gain == pytest.approx(brute, rel=1e-9)
    assert gain == pytest.approx(InformationGain(before)(facets, noise), rel=1e-9)
    assert low.information_gain()([], []) == 0.0


def test_lbmatern_in_its_basis_is_the_dense_lbmatern(small_tank):
    rank = 60
    dense = priors.lbmatern(small_tank, eigenpairs=rank)
    low = priors.lbmatern_lowrank(small_tank, rank)
    formed = low.basis @ low.coef @ low.basis.T
    _close(formed, dense.cov, rel=1e-12)
    assert low.trace == pytest.approx(small_tank.n_facets * priors.VARIANCE, rel=1e-12)
    assert 0.5 < low.info["captured"] < 1.0 and low.info["rank"] == rank


def test_the_rank_rule_follows_its_formula_and_is_monotone():
    area, length = 983.0, priors.LENGTHSCALE
    cut = 3 / length**2 * (1e-3 ** (-1 / 2.5) - 1)
    assert rank_rule(area, length) == math.ceil(area * cut / (4 * math.pi)) + 1
    assert rank_rule(2 * area, length) >= 2 * rank_rule(area, length) - 2  # linear in the area (Weyl)
    assert rank_rule(area, 2 * length) < rank_rule(area, length)  # ∝ 1 / l²: smoother fields need fewer
    assert rank_rule(area, length, tolerance=1e-4) > rank_rule(area, length, tolerance=1e-2)
    assert rank_rule(area, length, nu=2.5) < rank_rule(area, length, nu=0.5)  # smoother spectra decay faster
    for bad in (dict(area=-1.0, lengthscale=1.0), dict(area=1.0, lengthscale=0.0)):
        with pytest.raises(ValueError, match="expected a positive number"):
            rank_rule(**bad)


def test_a_rank_at_least_F_is_exact_and_truncation_reports_what_it_keeps(small_tank):
    dense = priors.matern_euclidean(small_tank)
    full = priors.truncated(dense, small_tank.n_facets + 10)
    _close(full.basis @ full.coef @ full.basis.T, dense.cov, rel=1e-12)
    assert full.info["captured"] == pytest.approx(1.0, rel=1e-12)
    part = priors.truncated(dense, 50)
    eigenvalues = np.linalg.eigvalsh(dense.cov)
    assert part.info["captured"] == pytest.approx(eigenvalues[-50:].sum() / eigenvalues.sum(), rel=1e-10)


def test_nystrom_reproduces_the_kernel_on_its_landmarks(small_tank):
    from ipp.geodesic import distances_from

    low = priors.mgp_nystrom(small_tank, 30)
    landmarks = priors.farthest_points(small_tank.centers, 30)
    rows = distances_from(small_tank, landmarks).astype(np.float32)  # as cached: float32 rows
    kernel = priors.matern32(rows[:, landmarks].astype(np.float64))
    kernel = 0.5 * (kernel + kernel.T)
    if np.linalg.eigvalsh(kernel)[0] > 1e-8:  # PD on these landmarks: nothing dropped, exact there
        _close(low.basis[landmarks] @ low.basis[landmarks].T, kernel, rel=1e-9)
    diagonal = np.einsum("ij,ij->i", low.basis, low.basis)
    assert np.all(diagonal <= priors.VARIANCE * (1 + 1e-9))  # a Nyström approximation never exceeds the kernel
    assert low.info["captured"] == pytest.approx(diagonal.sum() / (small_tank.n_facets * priors.VARIANCE))


def test_the_proxy_with_one_facet_per_patch_is_the_full_gain():
    rng, basis, coef, mean, mapped, _ = _problem(7)
    low = LowRankMap(mean, basis, coef, mapped)
    facets, noise = rng.integers(0, 150, 60), rng.uniform(0.01, 0.3, 60)
    identity = np.arange(150)
    proxy = LowRankMap(mean, basis, coef, mapped, proxy=(identity, basis)).information_gain()
    assert proxy(facets, noise) == pytest.approx(low.information_gain()(facets, noise), rel=1e-12)


def test_patches_are_area_weighted_means_of_the_facets_rows(small_tank):
    labels = patch_labels(small_tank.centers, small_tank.normals, small_tank.areas, 50)
    assert labels.min() == 0 and len(np.unique(labels)) == labels.max() + 1 <= 50
    rows = patch_rows(labels, small_tank.areas, small_tank.centers)  # the "basis" = the centres: patch centroids
    for patch in (0, labels.max()):
        members = labels == patch
        expected = np.average(small_tank.centers[members], axis=0, weights=small_tank.areas[members])
        np.testing.assert_allclose(rows[patch], expected, rtol=1e-12)
    # patches of one side: no patch mixes facets whose normals point apart (the tank's wall vs its floor)
    for patch in np.unique(labels):
        normals = small_tank.normals[labels == patch]
        assert np.min(normals @ normals.mean(axis=0)) > 0


def test_settings_and_limits_fail_in_one_line():
    for bad, match in ((dict(kind="sparse"), "map.kind='sparse'"), (dict(kind="lowrank", rank=0), "map.rank=0"),
                       (dict(kind="lowrank", tolerance=2.0), "map.tolerance=2.0"),
                       (dict(planning="proxy"), "needs map=lowrank")):
        with pytest.raises(ValueError, match=match):
            MapSettings(**bad)
    with pytest.raises(ValueError, match="map=dense: 20001 facets, expected at most 20000 .*use map=lowrank"):
        check_dense_size(20_001)


def test_health_flags_a_broken_low_rank_map():
    _, basis, coef, mean, mapped, _ = _problem(3)
    low = LowRankMap(mean, basis, coef, mapped)
    assert low.health()["covariance_ok"] is True
    low.root[0, 0] = np.nan
    assert low.health()["covariance_ok"] is False


@pytest.fixture(scope="module")
def small_world(small_tank):
    from ipp.planners import World

    return World.build(small_tank)


@pytest.mark.parametrize("planner", ["coverage", "random"])
def test_full_rank_low_rank_missions_equal_dense_ones(small_world, planner):
    """Coverage and random fly paths that do not depend on the map, so the same streams give the same
    readings: at rank >= F (the mGP prior's eigenvectors) Tr(P) and RMSE agree image by image to 1e-8."""
    from ipp.fields import heat
    from ipp.mission import run_mission
    from ipp.planners import CoveragePlanner, RandomPlanner

    scene = small_world.scene
    params = {"variance": priors.VARIANCE, "lengthscale": priors.LENGTHSCALE, "mean": priors.MEAN}

    def dense():
        return priors.mgp(scene, **params)

    truth = heat(scene, 0)
    runs = {}
    for kind in ("dense", "lowrank"):
        settings = MapSettings(kind=kind, rank=scene.n_facets if kind == "lowrank" else None)
        prior = build_prior(settings, scene, dense, "ipp.priors.mgp", params)
        make = CoveragePlanner if planner == "coverage" else RandomPlanner
        runs[kind] = run_mission(small_world, make(), prior, truth, 40.0, np.random.default_rng(1),
                                 np.random.default_rng(2))
    assert isinstance(from_prior(prior, scene.mapped), LowRankMap)
    dense_records, low_records = runs["dense"].records, runs["lowrank"].records
    assert len(dense_records) == len(low_records) >= 5
    for a, b in zip(dense_records, low_records, strict=True):
        assert (a["x"], a["y"], a["z"]) == (b["x"], b["y"], b["z"])
        assert b["trace"] == pytest.approx(a["trace"], rel=1e-8)
        assert b["rmse"] == pytest.approx(a["rmse"], rel=1e-8)
    assert runs["lowrank"].final_map.health()["covariance_ok"]
