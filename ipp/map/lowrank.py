"""The low-rank map backend (``map=lowrank``): P = Φ C Φᵀ in a K-dimensional basis, nothing F×F.

Φ (F, K) is the prior's basis (:class:`ipp.priors.LowRankPrior`: Laplace–Beltrami eigenfunctions for
``prior=lbmatern``, Nyström on geodesic landmarks for ``prior=mgp``, leading eigenvectors of any other dense
prior), fixed for the mission; only the mean (F,) and the K×K coefficient matrix change. Fusion (paper
Eq. 3–4) keeps C in square-root form, C = R Rᵀ: with ``B = r^(−1/2) ∘ Φ_V R`` (m, K) for readings of facets V
with noise variances r,

    M = I + Bᵀ B = U Uᵀ,   R⁺ = R U⁻ᵀ,   μ⁺ = μ + Φ R⁺ R⁺ᵀ Φ_Vᵀ r⁻¹ (y − μ_V),

the information form of Eq. 4 (C⁺ = R M⁻¹ Rᵀ = C − C Φ_Vᵀ (Φ_V C Φ_Vᵀ + diag r)⁻¹ Φ_V C by Woodbury): PSD by
construction, O(m K² + K³) per image, for any number m of readings (repeats included). R is kept lower
triangular (R⁺ re-triangularised by a QR, O(K³)), so every product Φ R is a BLAS triangular multiply: half the
flops of a general one (1.81× faster for the per-image variance at F = 100k, K = 704: `python -m ipp.bench.lowrank
variance`). Tr(P) over mapped
facets is Tr(C G) with G = Φ_mᵀ Φ_m (K, K) formed once; per-facet variances are the row norms of Φ R
(O(F K²), formed only when read, once per fusion at most).

The information gain (Eq. 5) of readings V on the map as it is: with H = Rᵀ G R (K, K),

    I = Tr(H) − Tr(M⁻¹ H)                      (K-space, O(|V| K² + K³))
      = Tr((I + B Bᵀ)⁻¹ B H Bᵀ)                (reading space, O(|V|² K + |V|³), Woodbury)

whichever is cheaper for |V| (repeats merged: precisions add, exact); Φ R and Φ R H are formed once per
objective (O(F K²)), so a candidate only gathers their rows.

The nugget (issue 24 item 12; the predictive-process correction of Finley et al. 2009, FITC in the GP
literature). K basis functions hold d_i = (Φ C0 Φᵀ)_ii of the prior variance k(i, i); without more, Tr(P)
collapses once the few smooth coefficients are pinned down. The field is modelled as f = μ0 + Φ a + ε with ε_i ~
N(0, r_i) independent, r_i = k(i, i) − d_i (:func:`ipp.map.lowrank_prior.prior`: the configured prior's
diagonal), so the prior's marginals are exact, and ε_i — one value per facet, read by every reading of facet i —
falls only when facet i is read. The exact posterior needs, per facet, only the summed precision p_i = Σ 1/σ²
and s_i = Σ (y − μ0_i)/σ² of its readings: eliminating ε (a Schur complement of the joint precision of (a, ε))
leaves a Gaussian regression of a on readings of facet i with precision e(p_i) = p_i / (1 + r_i p_i), and, with
u_i = 1/(1 + r_i p_i),

    E[f_i] = μ_s,i + r_i u_i (s_i − p_i (μ_s,i − μ0_i)),   Var f_i = u_i² (Φ C Φᵀ)_ii + r_i u_i,

μ_s = μ0 + Φ E[a] the basis part and C = Cov(a | readings). A fusion is therefore the update above by
pseudo-readings of the facets read, of precision δ_i = e(p_i + Δp_i) − e(p_i) = Δp_i u_i u⁺_i and value
z_i = μ0_i + Δs_i/Δp_i + r_i (p_i Δs_i/Δp_i − s_i), exact and in any order; Tr(P) over mapped facets is
Tr(C G_w) + Σ r_i u_i with G_w = Φ_mᵀ diag(u²) Φ_m, reweighted on the rows read (O(|V| K²)). The gain of a
candidate adds to the formulas above (with δ for the precisions and G_w for G) Σ_V Δ(u²)_i Φ_i C⁺ Φ_iᵀ (its
basis part is weighted less once the nugget takes over) and Σ_V r_i (u_i − u⁺_i) (the nugget's own fall).
r = 0 is the plain map: u = 1, δ = Δp, z the precision-weighted mean of a facet's readings.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
from scipy.linalg.lapack import dpotrf, dpotri

from ipp.map.dense import check_readings, fingerprint, merge_repeats

# the prior of a low-rank map has its own module; these names stay importable from here, their home until 612941d
from ipp.map.lowrank_prior import BASIS_PRIORS, RANK_CAP, check_truncated_size, rank_rule  # noqa: F401
from ipp.map.square_root import (
    gram,
    gram_sandwich,
    lower_triangular,
    row_norms,
    square_root,
    times_root,
    trace_of,
)


class LowRankMap:
    """Map of a scalar field f = μ0 + Φ a + ε over F facets (module docstring): a ~ N(0, C) in the basis, the
    nugget ε ~ N(0, diag(r)) independent per facet (r = 0: P = Φ C Φᵀ exactly).

    Attributes:
        mean: (F,) posterior mean of f.
        basis: (F, K) Φ, shared read-only by every copy.
        root: (K, K) R with R Rᵀ = C, the coefficients' posterior covariance (Cov(a | readings)).
        mapped: (F,) bool, the facets the metrics count.
        residual: (F,) r, the prior variance outside the basis (shared read-only).
        precision: (F,) p_i, the summed precisions 1/σ² of every reading of facet i so far.
    """

    def __init__(self, mean: np.ndarray, basis: np.ndarray, coef: np.ndarray, mapped: np.ndarray | None = None,
                 proxy: tuple[np.ndarray, np.ndarray] | None = None, residual: np.ndarray | None = None):
        """``mean`` (F,), ``basis`` Φ (F, K), ``coef`` C (K, K) symmetric PSD (its square root is taken by an
        eigendecomposition, negative round-off clipped); ``proxy`` (patch labels (F,), patch rows (P, K)):
        the planner's gain is scored on it (``map.planning=proxy``, :mod:`ipp.map.proxy`); ``residual`` (F,)
        r >= 0, the nugget's prior variances (None: zero, no nugget)."""
        self.mean = np.array(mean, dtype=np.float64).ravel()
        self.basis = np.ascontiguousarray(basis, dtype=np.float64)
        n = len(self.mean)
        if self.basis.ndim != 2 or self.basis.shape[0] != n:
            raise ValueError(f"LowRankMap: basis has shape {self.basis.shape}, expected ({n}, K) for {n} facets")
        k = self.basis.shape[1]
        coef = np.asarray(coef, dtype=np.float64)
        if coef.shape != (k, k):
            raise ValueError(f"LowRankMap: coef has shape {coef.shape}, expected ({k}, {k}) for rank {k}")
        self.residual = np.zeros(n) if residual is None else np.array(residual, dtype=np.float64).ravel()
        if self.residual.shape != (n,):
            raise ValueError(f"LowRankMap: residual has {self.residual.size} entries, expected one per facet ({n})")
        for label, array in (("mean", self.mean), ("basis", self.basis), ("coef", coef),
                             ("residual", self.residual)):
            if not np.all(np.isfinite(array)):
                raise ValueError(f"LowRankMap: {label} has NaN/inf entries, expected finite numbers")
        if np.any(self.residual < 0):
            raise ValueError(f"LowRankMap: residual has a negative entry ({self.residual.min()!r}), expected "
                             f"variances >= 0")
        self.root = square_root(coef)
        self.mapped = np.ones(n, dtype=bool) if mapped is None else np.array(mapped, dtype=bool).ravel()
        if self.mapped.shape != (n,):
            raise ValueError(f"LowRankMap: mapped has {self.mapped.size} entries, expected one per facet ({n})")
        self.nugget = bool(np.any(self.residual > 0))
        self.prior_mean = self.mean.copy()  # μ0, shared read-only by copies
        self.smooth = self.mean.copy()  # μ0 + Φ E[a]: the basis part of the mean
        self.precision = np.zeros(n)  # p_i = Σ 1/σ² over facet i's readings
        self.weighted = np.zeros(n)  # s_i = Σ (y − μ0_i)/σ² over facet i's readings
        # Gram matrices G_w = Φᵀ diag(u²) Φ over the mapped facets, and over all once asked (u = 1 at the prior)
        self._grams = [gram(self.basis[self.mapped]), None]
        self._variance: np.ndarray | None = None
        self.proxy = proxy

    @classmethod
    def from_prior(cls, prior, mapped: np.ndarray | None = None) -> LowRankMap:
        return cls(prior.mean, prior.basis, prior.coef, mapped, getattr(prior, "proxy", None),
                   getattr(prior, "residual", None))

    @property
    def rank(self) -> int:
        return self.basis.shape[1]

    def copy(self) -> LowRankMap:
        """An independent twin sharing the read-only basis, prior mean, residual and mask."""
        twin = object.__new__(LowRankMap)
        twin.__dict__.update(self.__dict__)
        for name in ("mean", "root", "smooth", "precision", "weighted"):
            setattr(twin, name, getattr(self, name).copy())
        # without a nugget the Gram matrices never change: shared; with one, each map reweights its own
        twin._grams = [None if g is None else g.copy() for g in self._grams] if self.nugget else self._grams
        twin._variance = None if self._variance is None else self._variance.copy()
        return twin

    @property
    def coef(self) -> np.ndarray:
        """(K, K) C = R Rᵀ."""
        return self.root @ self.root.T

    @property
    def shrink(self) -> np.ndarray:
        """(F,) u_i = 1 / (1 + r_i p_i): the share of facet i's basis part its nugget has not absorbed."""
        return 1.0 / (1.0 + self.residual * self.precision)

    # -- fusion (Eq. 3–4 in the basis, with the nugget) ------------------------------------------------

    def fuse(self, facets, values, noise_var) -> None:
        """Fuse readings ``values`` (m,) of ``facets`` (m,) with noise variances ``noise_var`` (m,) (Eq. 3–4,
        information form, module docstring)."""
        facets, values, noise_var = self._check(facets, values, noise_var)
        if len(facets):
            self._update(facets, noise_var, values)

    def fuse_covariance(self, facets, noise_var) -> None:
        """Covariance-only update (Eq. 4): the mean is left as it is (readings equal to it, zero innovation)."""
        facets, _, noise_var = self._check(facets, np.zeros(len(np.atleast_1d(facets))), noise_var)
        if len(facets):
            self._update(facets, noise_var, None)

    def _update(self, facets: np.ndarray, noise_var: np.ndarray, values: np.ndarray | None) -> None:
        """Readings merged per facet (precisions and precision-weighted deviations add: exact), then the
        coefficients take the pseudo-readings of :func:`_effective` and the nugget's sums p, s grow."""
        facets, inverse = np.unique(facets, return_inverse=True)
        added = np.bincount(inverse, weights=1.0 / noise_var, minlength=len(facets))  # Δp
        if values is None:  # readings equal to the mean: s grows by Δp (mean − μ0), the mean stays
            deviation = added * (self.mean[facets] - self.prior_mean[facets])
        else:
            deviation = np.bincount(inverse, weights=(values - self.prior_mean[facets[inverse]]) / noise_var,
                                    minlength=len(facets))  # Δs
        residual, before = self.residual[facets], self.precision[facets]
        old, new = 1.0 / (1.0 + residual * before), 1.0 / (1.0 + residual * (before + added))  # u, u⁺
        effective = added * old * new  # δ = Δp u u⁺ = e(p + Δp) − e(p), e(p) = p / (1 + r p)
        pseudo = None
        if values is not None:  # z − μ0 = Δs/Δp + r (p Δs/Δp − s): the coefficients' pseudo-reading
            pseudo = self.prior_mean[facets] + deviation / added + residual * (
                before * deviation / added - self.weighted[facets])
        self._coefficients(facets, effective, pseudo)
        self.precision[facets] += added
        self.weighted[facets] += deviation
        if self.nugget:
            self._reweight(facets, new**2 - old**2)
        if values is not None:
            self.mean = self._posterior_mean()
        self._variance = None

    def _coefficients(self, facets: np.ndarray, effective: np.ndarray, pseudo: np.ndarray | None) -> None:
        """a's information-form update (module docstring) by readings ``pseudo`` (None: covariance only) of
        ``facets`` with precisions ``effective``; the basis part of the mean follows."""
        weight = np.sqrt(effective)
        whitened = times_root(self.basis[facets], self.root) * weight[:, None]  # B (m, K)
        information = gram(whitened)  # Bᵀ B
        information.flat[:: self.rank + 1] += 1.0  # M = I + BᵀB, eigenvalues >= 1
        factor = sla.cholesky(information, lower=True, check_finite=False)  # U
        root = sla.solve_triangular(factor, self.root.T, lower=True, check_finite=False).T  # R U⁻ᵀ
        if pseudo is not None:
            residual = whitened.T @ ((pseudo - self.smooth[facets]) * weight)  # Bᵀ δ^(1/2) (z − μ_V)
            coefficients = root @ sla.solve_triangular(factor, residual, lower=True, check_finite=False)
            self.smooth += self.basis @ coefficients  # Φ R⁺ R⁺ᵀ Φ_Vᵀ δ (z − μ_V)
        self.root = lower_triangular(root)  # after the mean: its formula needs R U⁻ᵀ itself

    def _reweight(self, facets: np.ndarray, change: np.ndarray) -> None:
        """G_w += Φ_Vᵀ diag(Δ(u²)) Φ_V on the Gram matrices formed (the mapped one: mapped rows only)."""
        rows = self.basis[facets]
        for index, mask in ((0, self.mapped[facets]), (1, None)):
            if self._grams[index] is not None:
                weights = change if mask is None else change * mask
                product = rows.T @ (rows * weights[:, None])
                self._grams[index] = self._grams[index] + 0.5 * (product + product.T)

    def _posterior_mean(self) -> np.ndarray:
        """(F,) E[f] = μ_s + r u (s − p (μ_s − μ0)), μ_s the basis part (E[ε | a] shrinks toward the readings)."""
        if not self.nugget:
            return self.smooth.copy()
        return self.smooth + self.residual * self.shrink * (
            self.weighted - self.precision * (self.smooth - self.prior_mean))

    def _check(self, facets, values, noise_var):
        return check_readings(len(self.mean), facets, values, noise_var)

    # -- metrics --------------------------------------------------------------------------------------

    @property
    def variance(self) -> np.ndarray:
        """(F,) marginal variances u² diag(Φ C Φᵀ) + r u: row norms of Φ R, O(F K²), kept until the next
        fusion."""
        if self._variance is None:
            self._variance = row_norms(self.basis, self.root)
            if self.nugget:
                shrink = self.shrink
                self._variance = shrink**2 * self._variance + self.residual * shrink
        return self._variance.copy()

    def trace(self) -> float:
        """Tr(P) over the mapped facets = Tr(Rᵀ G_w R) + Σ_mapped r u (Eq. 5's quantity)."""
        return trace_of(self.root, self._grams[0]) + self._nugget_trace(self.mapped)

    def trace_all(self) -> float:
        """Tr(P) over every facet (``metrics.trace=all``)."""
        if self._grams[1] is None:
            self._grams[1] = gram(self.basis * self.shrink[:, None]) if self.nugget else gram(self.basis)
        return trace_of(self.root, self._grams[1]) + self._nugget_trace(None)

    def _nugget_trace(self, mask: np.ndarray | None) -> float:
        if not self.nugget:
            return 0.0
        part = self.residual * self.shrink
        return float(np.sum(part if mask is None else part[mask]))

    def rmse(self, truth: np.ndarray) -> float:
        """Root-mean-square error of the mean against the ground truth (F,) over mapped facets."""
        error = (self.mean - truth)[self.mapped]
        return float(np.sqrt(np.mean(error**2)))

    def nll(self, truth: np.ndarray) -> float:
        """Mean negative log-likelihood of the truth under the marginal Gaussians, over mapped facets (as the
        dense map's: a zero variance, outside the basis' span, is floored at the smallest float)."""
        if self._variance is None:
            self.variance  # noqa: B018 (forms and keeps it)
        variance = np.maximum(self._variance[self.mapped], np.finfo(float).tiny)
        error = (self.mean - truth)[self.mapped]
        return float(np.mean(0.5 * np.log(2 * np.pi * variance) + 0.5 * error**2 / variance))

    def information_gain(self):
        """:class:`LowRankGain` at full resolution, or on the patch proxy's rows (``map.planning=proxy``,
        :mod:`ipp.map.proxy`): a reading of facet i is then one of its patch ``labels[i]``."""
        if self.proxy is not None:
            labels, rows = self.proxy
            return LowRankGain(self, rows=rows, labels=labels)
        return LowRankGain(self)

    def fingerprint(self) -> tuple:
        """:func:`ipp.map.dense.fingerprint` of every array that defines the distribution (ipp.guard)."""
        return fingerprint(self.mean, self.root, self.smooth, self.precision, self.weighted, self.residual,
                           self.basis)

    def health(self) -> dict:
        """What a trial records about the final map (the keys of :func:`ipp.map.dense.covariance_health`).

        P = Φ R Rᵀ Φᵀ + diag(r u) is symmetric PSD by construction, so ``covariance_ok`` is that R and the
        mean are finite; ``final_trace`` is Tr(P) over every facet."""
        finite = bool(np.isfinite(self.root).all() and np.isfinite(self.mean).all())
        return {"final_symmetry_error": 0.0, "final_min_eigenvalue": None,
                "final_trace": self.trace_all() if finite else math.nan, "covariance_ok": finite}


class LowRankGain:
    """The fast information gain (Eq. 5) on a fixed :class:`LowRankMap` (module docstring): Φ R (F, K) and
    Φ R H (F, K) are formed once, a candidate gathers their rows of the facets it reads."""

    def __init__(self, gmap: LowRankMap, rows: np.ndarray | None = None, labels: np.ndarray | None = None):
        """``rows`` (F', K) and ``labels`` (F,): the basis rows readings refer to, facet i's being
        ``rows[labels[i]]`` (default the map's own Φ; a planning proxy passes its patch rows and labels,
        :mod:`ipp.map.proxy`). The nugget's terms are exact per facet either way."""
        basis = gmap.basis if rows is None else rows
        self.whitened = times_root(basis, gmap.root)  # Φ R
        self.reduction = gram_sandwich(gmap.root, gmap._grams[0])  # H = Rᵀ G_w R
        self.projected = self.whitened @ self.reduction  # Φ R H
        self.total = float(np.trace(self.reduction))
        self.rank = gmap.rank
        self.labels = labels
        self.n_facets = len(gmap.mean)
        # the nugget's state at this map (read-only views: the map is not changed while this gain is used)
        self.nugget = gmap.nugget
        self.residual, self.precision, self.mapped = gmap.residual, gmap.precision.copy(), gmap.mapped

    def __call__(self, facets, noise_var) -> float:
        """Gain of fusing readings of ``facets`` (m,) with variances ``noise_var`` (m,); 0 for none:

            Tr(C G_w) − Tr(C⁺ G_w) + Σ_V Δ(u²)_i Φ_i C⁺ Φ_iᵀ + Σ_V r_i (u_i − u⁺_i)   (mapped i only in the sums)

        with C⁺ the coefficients' covariance after readings of effective precisions δ (module docstring)."""
        facets, noise_var = merge_repeats(facets, noise_var)
        if len(facets) == 0:
            return 0.0
        if facets[0] < 0 or facets[-1] >= self.n_facets:
            raise IndexError(f"information gain: facet index {facets[0] if facets[0] < 0 else facets[-1]} "
                             f"out of range, expected 0..{self.n_facets - 1}")
        added = 1.0 / noise_var
        shrink, nugget = None, 0.0
        if self.nugget:
            residual, before = self.residual[facets], self.precision[facets]
            old, new = 1.0 / (1.0 + residual * before), 1.0 / (1.0 + residual * (before + added))
            added = added * old * new  # δ
            counted = self.mapped[facets]
            shrink = (old**2 - new**2) * counted  # how much of Φ_i C⁺ Φ_iᵀ leaves the mapped trace
            nugget = float(np.sum((residual * (old - new))[counted]))
        rows = facets if self.labels is None else self.labels[facets]
        if self.labels is not None:  # readings of one patch: their precisions (and trace weights) add
            rows, inverse = np.unique(rows, return_inverse=True)
            added = np.bincount(inverse, weights=added, minlength=len(rows))
            if shrink is not None:
                shrink = np.bincount(inverse, weights=shrink, minlength=len(rows))
        return self._smooth_gain(rows, added, shrink) + nugget

    def _smooth_gain(self, rows: np.ndarray, precision: np.ndarray, shrink: np.ndarray | None) -> float:
        """Tr(C G_w) − Tr(C⁺ G_w) (+ Σ shrink_i Φ_i C⁺ Φ_iᵀ when ``shrink`` is given) for readings of basis
        ``rows`` (u,) with precisions ``precision`` (u,), in K space or reading space, whichever is cheaper."""
        size = len(rows)
        weight = np.sqrt(precision)
        plain = self.whitened[rows]  # Φ_V R
        whitened = plain * weight[:, None]  # B (|V|, K)
        reweight = shrink is not None and bool(np.any(shrink > 0))
        if size >= self.rank:  # K-space: Tr(H) − Tr(M⁻¹ H), M = I + BᵀB
            information = gram(whitened, lower=True)
            information.flat[:: self.rank + 1] += 1.0
            factor, info = dpotrf(information, lower=1, overwrite_a=1)
            if info == 0:
                inverse, info = dpotri(factor, lower=1, overwrite_c=1)  # M⁻¹, lower triangle
            if info != 0:
                raise np.linalg.LinAlgError(f"information gain: M = I + BᵀB is not positive definite (LAPACK "
                                            f"info {info})")
            # Tr(M⁻¹ H) = 2 Σ_{i>j} M⁻¹_ij H_ij + Σ_i M⁻¹_ii H_ii, both symmetric (half of a cho_solve's flops)
            lower = np.tril(inverse)
            gain = self.total - float(2.0 * np.sum(lower * self.reduction) - np.dot(np.diagonal(inverse),
                                                                                    np.diagonal(self.reduction)))
            if reweight:  # Φ_i C⁺ Φ_iᵀ = (Φ R)_i M⁻¹ (Φ R)_iᵀ
                symmetric = lower + np.tril(inverse, -1).T
                gain += float(shrink @ np.einsum("ij,ij->i", plain @ symmetric, plain))
            return gain
        # reading space: Tr((I + B Bᵀ)⁻¹ B H Bᵀ)
        inner = gram(whitened.T)  # B Bᵀ (|V|, |V|)
        inner.flat[:: size + 1] += 1.0
        projected = self.projected[rows] * weight[:, None]  # B H
        factor = sla.cho_factor(inner, lower=True, check_finite=False)
        gain = float(np.sum(sla.cho_solve(factor, projected, check_finite=False) * whitened))
        if reweight:  # Φ_V C⁺ Φ_Vᵀ = δ^(−1/2) (I + B Bᵀ)⁻¹ B Bᵀ δ^(−1/2): its diagonal
            solved = sla.cho_solve(factor, whitened, check_finite=False)
            gain += float(shrink @ (np.einsum("ij,ij->i", solved, plain) / weight))
        return gain
