"""Hyperparameters learned in flight (issue 16): ``prior.learn=true`` re-estimates the prior kernel's σ_f² and
length scale l by maximising the log marginal likelihood of the measurements so far, rebuilds the prior and
re-fuses every measurement, so that the map is the exact posterior under the new hyperparameters.

- Kernel: the mGP prior itself (``ipp.priors.mgp``: geodesic Matérn 3/2, paper Eq. 1, repaired to the nearest
  PSD matrix), so the likelihood is exactly that of the prior the map is rebuilt from. The geodesic kernel is
  not positive definite before the repair (at long length scales ``K_VV + R`` is indefinite even with the
  noise), and each repair is an F×F eigendecomposition, so l ranges over a grid (:func:`lengthscale_grid`:
  the configured prior's l, ``prior.lengthscale``, times 2^(k/``per_octave``), within the bounds; each grid
  value's repaired unit-variance matrix is an mGP cache entry on the geodesics of ``geodesic.method``, built once
  per scene) while σ_f² is continuous: ``mgp(σ_f², l) = σ_f² · mgp(1, l)``
  (the repair commutes with scaling).
- Data: all readings so far, repeated facets merged (precisions add, values precision-weighted). The merged
  likelihood differs from the likelihood of the raw readings by a constant that does not depend on the
  hyperparameters (tests/test_learn.py checks it), so both have the same maximiser; the merged batch also
  gives exactly the posterior of all readings (Gaussian sufficient statistics).
- Objective: ``log p(y | σ_f², l) = −½ rᵀ A⁻¹ r − ½ log|A| − n/2 log 2π``, ``A = σ_f² U_VV(l) + R``, ``r = y − μ0_V``.
  With ``B = R^(−½) U_VV R^(−½) = Q Λ Qᵀ`` (one |V|×|V| eigendecomposition per l) and ``w = Qᵀ R^(−½) r``, it is
  ``−½ Σ w_i² / (σ_f² λ_i + 1) − ½ Σ log(σ_f² λ_i + 1) − ½ Σ log r_i − n/2 log 2π``: the profile over σ_f² is a
  bounded 1-D search (scipy ``minimize_scalar``, bounded, in log σ_f²; no gradients needed), and l moves on the
  grid by hill-climbing from the current estimate (both neighbours of the best value so far, until neither
  is better): a local maximum of the profile likelihood on the grid.
- Schedule (``prior.learn_every``): before every ``learn_every``-th replan of the mission (of any UAV in a
  fleet), from the first replan on (t = 0 then, on the start image alone); the constant prior mean is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize_scalar

from ipp.priors import LENGTHSCALE, Prior

LEARNABLE = ("mgp",)
"""Priors whose hyperparameters ``prior.learn=true`` re-estimates (the mesh kernel of the paper)."""
VARIANCE_BOUNDS = (0.01, 100.0)
"""``prior.learn_variance``: bounds of σ_f² (a field normalised to [0, 1] has variance ≤ 0.25; a GP draw
``field=gp`` has the prior's 1.82 by default)."""
LENGTHSCALE_BOUNDS = (1.0, 15.0)
"""``prior.learn_lengthscale``: bounds of l in m (the tank is 6 m in radius and 20 m tall)."""
PER_OCTAVE = 4
"""``prior.learn_per_octave``: grid values of l per doubling (neighbours 19 % apart)."""
VARIANCE_TOLERANCE = 1e-4  # of log σ_f² in the bounded 1-D search


class LearnError(ValueError):
    """A learning setting that cannot be used; the message names the value and what was expected."""


def check_bounds(name: str, bounds) -> tuple[float, float]:
    """``bounds`` as a (low, high) pair of positive finite floats with low < high, or a one-line LearnError."""
    try:
        low, high = (float(value) for value in bounds)
    except (TypeError, ValueError):
        raise LearnError(f"{name}={bounds!r}, expected [low, high] positive numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and 0 < low < high):
        raise LearnError(f"{name}={[low, high]!r}, expected [low, high] with 0 < low < high")
    return low, high


def merge_readings(facets, values, noise_var) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge readings of repeated facets: (unique facets (u,), precision-weighted values (u,), merged variances
    (u,) = 1 / Σ 1/r_i). Exact for Gaussian fusion: the merged batch gives the same posterior as all readings."""
    facets = np.asarray(facets, dtype=np.int64).ravel()
    values = np.asarray(values, dtype=np.float64).ravel()
    noise_var = np.asarray(noise_var, dtype=np.float64).ravel()
    unique, inverse = np.unique(facets, return_inverse=True)
    precision = np.bincount(inverse, weights=1.0 / noise_var, minlength=len(unique))
    weighted = np.bincount(inverse, weights=values / noise_var, minlength=len(unique))
    return unique, weighted / precision, 1.0 / precision


def lengthscale_grid(bounds=LENGTHSCALE_BOUNDS, per_octave: int = PER_OCTAVE,
                     anchor: float = LENGTHSCALE) -> np.ndarray:
    """The length scales l may take: ``anchor · 2^(k / per_octave)`` for every integer k within ``bounds``
    (ascending; the anchor, the configured prior's l (:class:`Learner` passes ``prior.lengthscale``), is on it
    when within the bounds, so are 2× and 0.5× of it)."""
    low, high = check_bounds("prior.learn_lengthscale", bounds)
    if isinstance(anchor, bool) or not (isinstance(anchor, int | float | np.floating) and math.isfinite(anchor)
                                        and anchor > 0):
        raise LearnError(f"prior.lengthscale={anchor!r}, expected a positive number (the grid's anchor)")
    if isinstance(per_octave, bool) or not isinstance(per_octave, int | np.integer) or per_octave < 1:
        raise LearnError(f"prior.learn_per_octave={per_octave!r}, expected a positive integer")
    steps = np.arange(math.ceil(per_octave * math.log2(low / anchor) - 1e-9),
                      math.floor(per_octave * math.log2(high / anchor) + 1e-9) + 1)
    if len(steps) == 0:
        raise LearnError(f"prior.learn_lengthscale={[low, high]!r} holds no grid value {anchor:g}·2^(k/{per_octave}), "
                         "expected wider bounds")
    return anchor * 2.0 ** (steps / per_octave)


class GeodesicMatern:
    """The mGP prior of ``scene`` as a function of (σ_f², l): ``σ_f² · mgp(scene, 1, l)`` (the repaired unit-variance
    matrix from the mGP cache, kept in memory once read), with constant mean ``mean``, on the geodesics of
    ``geodesic_method`` (``geodesic.method``: the refit rebuilds the map's own mGP prior)."""

    def __init__(self, scene, mean: float, cache=None, geodesic_method: str = "auto"):
        from ipp.geodesic import resolve_method

        resolve_method(geodesic_method, 1)  # a bad method is named before anything is computed
        self.scene, self.mean, self.cache, self.geodesic_method = scene, float(mean), cache, geodesic_method
        self._units: dict[float, Prior] = {}

    def unit(self, lengthscale: float) -> Prior:
        """``ipp.priors.mgp(scene, variance=1, lengthscale, geodesic_method=...)`` (cached on disk and here)."""
        from ipp.priors import mgp

        key = float(lengthscale)
        if key not in self._units:
            self._units[key] = mgp(self.scene, variance=1.0, lengthscale=key, mean=self.mean, cache=self.cache,
                                   geodesic_method=self.geodesic_method)
        return self._units[key]

    def prior(self, variance: float, lengthscale: float) -> Prior:
        """The map's prior at (σ_f², l): the unit matrix scaled (its repair figures scaled alike)."""
        unit = self.unit(lengthscale)
        return Prior("mgp", unit.mean.copy(), variance * unit.cov, variance * unit.min_eigenvalue,
                     variance * unit.correction)


def _spectrum(kernel: GeodesicMatern, facets, values, noise_var, lengthscale: float):
    """(λ (n,), w (n,), Σ log r) of the whitened unit block ``R^(−½) U_VV R^(−½) = Q Λ Qᵀ``, ``w = Qᵀ R^(−½) r``.
    λ is clipped at 0: U is PSD, a negative value is round-off of its repair."""
    scale = 1.0 / np.sqrt(noise_var)
    block = kernel.unit(lengthscale).cov[np.ix_(facets, facets)] * scale[:, None] * scale[None, :]
    eigenvalues, vectors = sla.eigh(block, overwrite_a=True, check_finite=False)
    whitened = vectors.T @ ((np.asarray(values, dtype=float) - kernel.mean) * scale)
    return np.maximum(eigenvalues, 0.0), whitened, float(np.log(noise_var).sum())


def _profile_value(spectrum, variance: float) -> float:
    eigenvalues, whitened, log_noise = spectrum
    spread = variance * eigenvalues + 1.0
    return float(-0.5 * np.sum(whitened**2 / spread) - 0.5 * np.sum(np.log(spread)) - 0.5 * log_noise
                 - 0.5 * len(whitened) * math.log(2 * math.pi))


def log_marginal_likelihood(kernel: GeodesicMatern, facets, values, noise_var, variance: float,
                            lengthscale: float) -> float:
    """log p(y | σ_f², l) of merged readings (``facets`` unique) under the prior ``kernel.prior(σ_f², l)``."""
    return _profile_value(_spectrum(kernel, facets, values, noise_var, lengthscale), variance)


def _best_variance(spectrum, bounds: tuple[float, float]) -> tuple[float, float]:
    """(σ_f², log-likelihood) maximising the profile at one l within ``bounds`` (bounded search in log σ_f²)."""
    result = minimize_scalar(lambda s: -_profile_value(spectrum, math.exp(s)), method="bounded",
                             bounds=(math.log(bounds[0]), math.log(bounds[1])),
                             options={"xatol": VARIANCE_TOLERANCE})
    return math.exp(float(result.x)), float(-result.fun)


@dataclass
class Fit:
    """One re-estimate: the hyperparameters, the log marginal likelihood there, the merged facets it used and
    the length scales whose profile it evaluated."""

    variance: float
    lengthscale: float
    log_likelihood: float
    n_facets: int
    visited: int


def fit(kernel: GeodesicMatern, facets, values, noise_var, start: tuple[float, float],
        variance_bounds=VARIANCE_BOUNDS, grid: np.ndarray | None = None) -> Fit:
    """Maximise log p(y | σ_f², l) (module docstring): σ_f² continuous within ``variance_bounds``, l on ``grid``
    (default :func:`lengthscale_grid` anchored at ``start[1]``) by hill-climbing from the grid value nearest
    ``start[1]``. Readings may repeat facets: they are merged first."""
    facets, values, noise_var = merge_readings(facets, values, noise_var)
    bounds = check_bounds("prior.learn_variance", variance_bounds)
    grid = lengthscale_grid(anchor=start[1]) if grid is None else np.asarray(grid, dtype=float)
    profiles: dict[int, tuple[float, float]] = {}

    def profile(k: int) -> tuple[float, float]:
        if k not in profiles:
            profiles[k] = _best_variance(_spectrum(kernel, facets, values, noise_var, grid[k]), bounds)
        return profiles[k]

    best = int(np.argmin(np.abs(np.log(grid) - math.log(start[1]))))
    while True:
        neighbours = [k for k in (best - 1, best + 1) if 0 <= k < len(grid)]
        better = max(neighbours, key=lambda k: profile(k)[1], default=best)
        if not profile(better)[1] > profile(best)[1]:
            break
        best = better
    variance, value = profile(best)
    return Fit(variance, float(grid[best]), value, len(facets), len(profiles))


@dataclass
class Learner:
    """The in-flight schedule: every ``every``-th call of :meth:`maybe_refit` (one per replan) re-estimates
    (σ_f², l) from every reading so far and returns the prior rebuilt there; the mission then re-fuses the
    readings into a map made from it (:func:`refit_map`). ``history`` has one :class:`Fit` per re-estimate.
    The l grid is anchored at the initial ``lengthscale``, the configured ``prior.lengthscale``."""

    kernel: GeodesicMatern
    variance: float
    lengthscale: float
    every: int = 1
    variance_bounds: tuple[float, float] = VARIANCE_BOUNDS
    lengthscale_bounds: tuple[float, float] = LENGTHSCALE_BOUNDS
    per_octave: int = PER_OCTAVE
    calls: int = 0
    history: list[Fit] = field(default_factory=list)

    def __post_init__(self):
        if isinstance(self.every, bool) or not isinstance(self.every, int | np.integer) or self.every < 1:
            raise LearnError(f"prior.learn_every={self.every!r}, expected a positive integer (replans per re-estimate)")
        self.variance_bounds = check_bounds("prior.learn_variance", self.variance_bounds)
        self.grid = lengthscale_grid(self.lengthscale_bounds, self.per_octave, anchor=self.lengthscale)

    def maybe_refit(self, facets, values, noise_var) -> Prior | None:
        """Count one replan; on schedule, re-estimate from the readings (facets, values, noise_var) and return
        the rebuilt prior, else None."""
        self.calls += 1
        if (self.calls - 1) % self.every or len(facets) == 0:
            return None
        result = fit(self.kernel, facets, values, noise_var, (self.variance, self.lengthscale),
                     self.variance_bounds, self.grid)
        self.history.append(result)
        self.variance, self.lengthscale = result.variance, result.lengthscale
        return self.kernel.prior(self.variance, self.lengthscale)


def refit_map(prior: Prior, mapped: np.ndarray, facets, values, noise_var):
    """A fresh map from ``prior`` with every reading (facets, values, noise_var) fused as one merged batch: the
    exact posterior of all readings under ``prior`` (any map backend of :func:`ipp.map.from_prior`)."""
    from ipp.map import from_prior

    gmap = from_prior(prior, mapped)
    if len(facets):
        gmap.fuse(*merge_readings(facets, values, noise_var))
    return gmap


__all__ = ["LEARNABLE", "LENGTHSCALE_BOUNDS", "PER_OCTAVE", "VARIANCE_BOUNDS", "Fit", "GeodesicMatern", "LearnError",
           "Learner", "check_bounds", "fit", "lengthscale_grid", "log_marginal_likelihood", "merge_readings",
           "refit_map"]
