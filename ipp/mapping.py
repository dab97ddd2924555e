"""The Gaussian surface map: mean and covariance over facets, Kalman fusion (paper §IV-B, Eq. 3–4).

``fuse`` is the only mutator: it updates the map in place, because the covariance is a dense F×F matrix
and a copy per measurement would double the memory traffic. Planners never call it; they work on
``copy()`` or on the covariance read-only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg as sla
from scipy.linalg.blas import dsyrk

if TYPE_CHECKING:
    from ipp.priors import Prior


class GaussianMap:
    """Map of a scalar field over F facets.

    Attributes:
        mean: (F,) posterior mean.
        cov: (F, F) posterior covariance, symmetric PSD.
        mapped: (F,) bool, facets the metrics count (unmapped facets are still estimated, via correlation).
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray, mapped: np.ndarray | None = None):
        self.mean = np.array(mean, dtype=np.float64)
        self.cov = np.array(cov, dtype=np.float64)
        n = len(self.mean)
        if self.cov.shape != (n, n):
            raise ValueError(f"GaussianMap: cov has shape {self.cov.shape}, expected ({n}, {n}) for {n} facets")
        self.mapped = np.ones(n, dtype=bool) if mapped is None else np.asarray(mapped, dtype=bool)

    @classmethod
    def from_prior(cls, prior: Prior, mapped: np.ndarray | None = None) -> GaussianMap:
        return cls(prior.mean, prior.cov, mapped)

    def copy(self) -> GaussianMap:
        return GaussianMap(self.mean, self.cov, self.mapped)

    # -- fusion ---------------------------------------------------------------------------------------

    def _gain_factor(self, facets: np.ndarray, noise_var: np.ndarray) -> tuple[np.ndarray, tuple]:
        """``W = L⁻¹ H P`` (m, F) with ``L Lᵀ = S = H P Hᵀ + R``, so that ``P⁺ = P − Wᵀ W`` (Eq. 4)."""
        innovation = self.cov[np.ix_(facets, facets)] + np.diag(noise_var)
        factor = sla.cho_factor(innovation, lower=True, check_finite=False)
        whitened = sla.solve_triangular(factor[0], self.cov[facets], lower=True, check_finite=False)
        return whitened, factor

    def fuse(self, facets, values, noise_var) -> None:
        """Fuse measurements ``values`` (m,) of ``facets`` (m,) with noise variances ``noise_var`` (m,).

        Paper Eq. 3–4 with H selecting the observed facets (a facet may repeat) and R = diag(noise_var),
        written as ``P⁺ = P − Wᵀ W``, ``μ⁺ = μ + Wᵀ L⁻¹ (y − H μ)`` with ``W = L⁻¹ H P`` and ``L`` the
        Cholesky factor of ``S = H P Hᵀ + R``: the subtracted term is PSD by construction and P is
        re-symmetrised, which keeps it symmetric and PSD over hundreds of fusions.
        """
        facets, values, noise_var = self._check(facets, values, noise_var)
        if len(facets) == 0:
            return
        whitened, factor = self._gain_factor(facets, noise_var)
        residual = sla.solve_triangular(factor[0], values - self.mean[facets], lower=True, check_finite=False)
        self.mean += whitened.T @ residual
        self._downdate(whitened)

    def fuse_covariance(self, facets, noise_var) -> None:
        """Covariance-only update (Eq. 4): what planning uses, since P⁺ does not depend on the values."""
        facets, _, noise_var = self._check(facets, np.zeros(len(np.atleast_1d(facets))), noise_var)
        if len(facets):
            self._downdate(self._gain_factor(facets, noise_var)[0])

    def _downdate(self, whitened: np.ndarray) -> None:
        self.cov -= whitened.T @ whitened
        self.cov += self.cov.T
        self.cov *= 0.5

    def _check(self, facets, values, noise_var):
        facets = np.asarray(facets, dtype=np.int64).ravel()
        values = np.asarray(values, dtype=np.float64).ravel()
        noise_var = np.broadcast_to(np.asarray(noise_var, dtype=np.float64), facets.shape)
        if values.shape != facets.shape:
            raise ValueError(f"fuse: {len(values)} values for {len(facets)} facets, expected one per facet")
        outside = facets[(facets < 0) | (facets >= len(self.mean))]
        if len(outside):
            raise ValueError(f"fuse: facet index {outside[0]} out of range, expected 0..{len(self.mean) - 1}")
        if not (np.all(noise_var > 0) and np.all(np.isfinite(noise_var))):
            raise ValueError("fuse: noise variances must be positive and finite")
        if not np.all(np.isfinite(values)):
            raise ValueError("fuse: measured values must be finite")
        return facets, values, noise_var

    # -- metrics over mapped facets -------------------------------------------------------------------

    @property
    def variance(self) -> np.ndarray:
        """(F,) marginal variances (the diagonal of P)."""
        return np.diagonal(self.cov).copy()

    def trace(self) -> float:
        """Tr(P) over the mapped facets: the uncertainty the planner reduces (paper Eq. 5)."""
        return float(np.diagonal(self.cov)[self.mapped].sum())

    def rmse(self, truth: np.ndarray) -> float:
        """Root-mean-square error of the mean against the ground truth (F,) over mapped facets."""
        error = (self.mean - truth)[self.mapped]
        return float(np.sqrt(np.mean(error**2)))

    def nll(self, truth: np.ndarray) -> float:
        """Mean negative log-likelihood of the truth under the marginal Gaussians, over mapped facets."""
        variance = np.maximum(np.diagonal(self.cov)[self.mapped], np.finfo(float).tiny)
        error = (self.mean - truth)[self.mapped]
        return float(np.mean(0.5 * np.log(2 * np.pi * variance) + 0.5 * error**2 / variance))


def _gram(columns: np.ndarray) -> np.ndarray:
    """``A Aᵀ`` (F, F) for ``A`` (F, m) by BLAS syrk: one triangle, half the flops of a general product."""
    upper = dsyrk(1.0, columns, trans=0, lower=0)
    return np.triu(upper) + np.triu(upper, 1).T


def merge_repeats(facets, noise_var) -> tuple[np.ndarray, np.ndarray]:
    """Merge repeated facets of a batch of measurements: precisions add.

    Exact for the covariance update (Eq. 4): k readings of one facet with variances r_i inform it like one
    reading of variance 1 / Σ 1/r_i. Returns ``(unique facets (u,), merged variances (u,))``.
    """
    unique, inverse = np.unique(np.asarray(facets, dtype=np.int64), return_inverse=True)
    precision = np.bincount(inverse, weights=1.0 / np.asarray(noise_var, dtype=np.float64), minlength=len(unique))
    return unique, 1.0 / precision


class InformationGain:
    """Fast information gain ``I = Tr(P⁻) − Tr(P⁺)`` over mapped facets (paper Eq. 5) on a fixed map.

    For a batch of readings of facets V (repeats merged) with noise R = diag(r_V), the covariance update is
    order-free, and ``Tr_m(P⁻) − Tr_m(P⁺) = Tr(S⁻¹ (P W P)_VV)`` with ``S = P_VV + R`` and ``W`` the
    diagonal mask of mapped facets. ``P W P`` (F, F) is formed once per replan; each candidate then costs
    one |V|×|V| Cholesky instead of a full O(F²·|V|) update per reading.
    """

    def __init__(self, gmap: GaussianMap):
        self.cov = gmap.cov  # read only
        self.cov_squared = _gram(gmap.cov[:, gmap.mapped])

    def __call__(self, facets, noise_var) -> float:
        """Gain of fusing readings of ``facets`` (m,) with variances ``noise_var`` (m,); 0 for none."""
        facets, noise_var = merge_repeats(facets, noise_var)
        if len(facets) == 0:
            return 0.0
        block = np.ix_(facets, facets)
        factor = sla.cho_factor(self.cov[block] + np.diag(noise_var), lower=True, check_finite=False)
        return float(np.trace(sla.cho_solve(factor, self.cov_squared[block], check_finite=False)))
