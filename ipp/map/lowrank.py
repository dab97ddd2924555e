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
collapses once the few smooth coefficients are pinned down. The field is modelled as f = μ0 + Φ a + ε with
ε_i ~ N(0, r_i) independent, r_i = k(i, i) − d_i (:func:`prior`: the configured prior's diagonal), so the prior's
marginals are exact, and ε_i — one value per facet, read by every reading of facet i — falls only when facet i
is read. The exact posterior needs, per facet, only the summed precision p_i = Σ 1/σ² and s_i = Σ (y − μ0_i)/σ²
of its readings: eliminating ε (a Schur complement of the joint precision of (a, ε)) leaves a Gaussian
regression of a on readings of facet i with precision e(p_i) = p_i / (1 + r_i p_i), and, with u_i = 1/(1 + r_i p_i),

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

import dataclasses
import inspect
import math

import numpy as np
import scipy.linalg as sla
from scipy.linalg.blas import dsyrk, dtrmm
from scipy.linalg.lapack import dpotrf, dpotri

from ipp.map.dense import check_readings, fingerprint, merge_repeats

RANK_CAP = 4000
"""Largest rank the rule proposes (Φ is F × K float64: 3.2 GB at 100k facets and K = 4000)."""


def rank_rule(area: float, lengthscale: float, nu: float = 1.5, tolerance: float = 1e-3) -> int:
    """K for ``map.rank=null``: the number of Laplace–Beltrami eigenpairs below the cut where the Matérn-ν
    spectral density on a surface, S(λ) ∝ (2ν/l² + λ)^(−ν−1), has dropped to ``tolerance`` of S(0):

        λ_cut = (2ν / l²) (tolerance^(−1/(ν+1)) − 1),   K = ⌈A λ_cut / 4π⌉ + 1   (Weyl: N(λ) ≈ A λ / 4π)

    for a mesh of area A (m²); +1 for the constant eigenfunction. The tail beyond λ_cut holds about
    tolerance^(ν/(ν+1)) of the trace (1.6 % for ν = 3/2 and 1e-3); each prior reports what its basis captured.
    """
    for label, value in (("area", area), ("lengthscale", lengthscale), ("nu", nu)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"rank_rule: {label}={value!r}, expected a positive number")
    if not 0 < tolerance < 1:
        raise ValueError(f"map.tolerance={tolerance!r}, expected a number in (0, 1)")
    cut = 2 * nu / lengthscale**2 * (tolerance ** (-1.0 / (nu + 1.0)) - 1.0)
    return int(min(RANK_CAP, math.ceil(area * cut / (4 * math.pi)) + 1))


def prior(settings, scene, dense, target: str, params: dict, cache=None):
    """The :class:`ipp.priors.LowRankPrior` of the configured prior (``target``, settings ``params``) for
    ``map=lowrank`` with ``settings`` (:class:`ipp.map.MapSettings`).

    K = ``settings.rank``, or :func:`rank_rule` of the scene's area and the prior's length scale (and ν);
    K >= F (>= V − 2 for lbmatern's eigenpairs) is exact. ``prior=lbmatern``: its Laplace–Beltrami basis
    (:func:`ipp.priors.lbmatern_lowrank`, the ``eigenpairs`` setting replaced by K); ``prior=mgp``: Nyström on K
    landmarks (:func:`ipp.priors.mgp_nystrom`), or, when K >= F, the dense mGP prior's eigenvectors; any other
    prior: ``dense()`` (within the dense size limit) and its K leading eigenvectors
    (:func:`ipp.priors.truncated`).

    Each carries its nugget (module docstring) r = k(i, i) − diag(Φ C Φᵀ) for k the configured prior:
    lbmatern's E = ``eigenpairs`` (K eigenpairs if more) normalised as :func:`ipp.priors.lbmatern`, its basis
    the first K of them (so E eigenpairs are computed when K < E), r their tail; mgp's σ² (Nyström's
    shortfall, the classical FITC); any other the dense prior's diagonal."""
    from ipp import priors

    name = target.rsplit(".", 1)[-1]
    settings_of = {key: value for key, value in params.items() if key != "_target_"}
    lengthscale = float(settings_of.get("lengthscale", priors.LENGTHSCALE))
    nu = float(settings_of.get("nu", 1.5))
    rule = settings.rank is None
    rank = rank_rule(float(scene.areas.sum()), lengthscale, nu, settings.tolerance) if rule else int(settings.rank)
    if name == "lbmatern":
        eigenpairs = int(settings_of.pop("eigenpairs", inspect.signature(priors.lbmatern).parameters[
            "eigenpairs"].default))
        made = _lbmatern_split(priors.lbmatern_lowrank(scene, max(rank, eigenpairs), cache=cache, **settings_of),
                               rank)
    elif name == "mgp" and rank < scene.n_facets:
        made = priors.mgp_nystrom(scene, rank, cache=cache, **settings_of)
        variance = float(settings_of.get("variance", priors.VARIANCE))
        made = _with_residual(made, np.full(scene.n_facets, variance))  # the kernel's diagonal is σ²
    else:
        check_truncated_size(name, scene.n_facets)
        if scene.n_facets > priors.MAX_FACETS:  # prior=mgp with map.rank >= F: that is the dense mGP prior
            raise ValueError(f"map=lowrank prior={name} map.rank={rank}: a rank >= F ({scene.n_facets} facets) is "
                             f"the dense prior, expected at most {priors.MAX_FACETS} facets; use map.rank=null")
        full = dense()
        made = _with_residual(priors.truncated(full, rank), np.diagonal(full.cov))
    made.info.update({"rank_rule": rule, "requested_rank": rank, "tolerance": float(settings.tolerance),
                      "planning": settings.planning})
    if settings.planning == "proxy":
        from ipp.map.proxy import patch_labels, patch_rows

        labels = patch_labels(scene.centers, scene.normals, scene.areas, settings.patches)
        made = dataclasses.replace(made, proxy=(labels, patch_rows(labels, scene.areas, made.basis)))
        made.info["patches"] = int(labels.max()) + 1
    return made


RESIDUAL_RTOL = 1e-10
"""A nugget r_i below this fraction of k(i, i) is round-off of an exact basis (rank >= F), set to 0."""


def _basis_variance(made) -> np.ndarray:
    """(F,) diag(Φ C Φᵀ) of a :class:`ipp.priors.LowRankPrior`."""
    return _row_norms(made.basis, _square_root(made.coef))


def _with_residual(made, diagonal: np.ndarray, part: np.ndarray | None = None):
    """``made`` with its nugget r = ``diagonal`` − diag(Φ C Φᵀ) (``part``: r itself, computed without the
    cancellation), round-off (:data:`RESIDUAL_RTOL`) and clipped negatives set to 0, and ``info["residual"]``
    the nugget's share of the prior's trace."""
    residual = diagonal - _basis_variance(made) if part is None else np.array(part, dtype=np.float64)
    residual = np.where(residual > RESIDUAL_RTOL * np.abs(diagonal), residual, 0.0)
    made.info["residual"] = float(residual.sum() / diagonal.sum())
    return dataclasses.replace(made, residual=residual if residual.any() else None)


def _lbmatern_split(full, rank: int):
    """The lbmatern prior of ``full``'s E eigenpairs (the configured ``eigenpairs``, or K if larger) in its
    first ``rank`` = K: Φ_K, C_K as in ``full`` (not rescaled), and the nugget r_i = Σ_{k>K} C_kk Φ_ik², so
    the marginals are exactly the configured prior's (:func:`ipp.priors.lbmatern`'s diagonal)."""
    if rank >= full.basis.shape[1]:
        return _with_residual(full, _basis_variance(full))
    weights = np.diagonal(full.coef)
    head, tail = full.basis[:, :rank], full.basis[:, rank:]
    part = np.einsum("ij,ij,j->i", tail, tail, weights[rank:])
    made = dataclasses.replace(full, basis=np.ascontiguousarray(head), coef=np.diag(weights[:rank]),
                               info=dict(full.info))
    kept = float(weights[:rank] @ np.einsum("ij,ij->j", head, head))
    # captured: of the infinite-rank Matérn's trace, the basis holds its share of the E eigenpairs' part
    made.info.update({"rank": rank, "eigenpairs": full.basis.shape[1],
                      "captured": full.info["captured"] * kept / (kept + float(part.sum()))})
    return _with_residual(made, _basis_variance(made) + part, part)


BASIS_PRIORS = ("lbmatern", "mgp")
"""Priors ``map=lowrank`` builds in a basis without forming F×F; any other is truncated from its dense matrix."""


def check_truncated_size(name: str, n_facets: int) -> None:
    """Raise a one-line ValueError if prior ``name`` (not one of :data:`BASIS_PRIORS`) would need an F×F matrix
    bigger than the dense limit."""
    from ipp.map.dense import MAX_FACETS

    if name not in BASIS_PRIORS and n_facets > MAX_FACETS:
        raise ValueError(f"map=lowrank prior={name}: {n_facets} facets, expected at most {MAX_FACETS} (this prior "
                         f"exists only as an F×F matrix, truncated to the basis); use prior=lbmatern or prior=mgp")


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
        self.root = _square_root(coef)
        self.mapped = np.ones(n, dtype=bool) if mapped is None else np.array(mapped, dtype=bool).ravel()
        if self.mapped.shape != (n,):
            raise ValueError(f"LowRankMap: mapped has {self.mapped.size} entries, expected one per facet ({n})")
        self.nugget = bool(np.any(self.residual > 0))
        self.prior_mean = self.mean.copy()  # μ0, shared read-only by copies
        self.smooth = self.mean.copy()  # μ0 + Φ E[a]: the basis part of the mean
        self.precision = np.zeros(n)  # p_i = Σ 1/σ² over facet i's readings
        self.weighted = np.zeros(n)  # s_i = Σ (y − μ0_i)/σ² over facet i's readings
        # Gram matrices G_w = Φᵀ diag(u²) Φ over the mapped facets, and over all once asked (u = 1 at the prior)
        self._grams = [_gram(self.basis[self.mapped]), None]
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
        whitened = _times_root(self.basis[facets], self.root) * weight[:, None]  # B (m, K)
        information = _gram(whitened)  # Bᵀ B
        information.flat[:: self.rank + 1] += 1.0  # M = I + BᵀB, eigenvalues >= 1
        factor = sla.cholesky(information, lower=True, check_finite=False)  # U
        root = sla.solve_triangular(factor, self.root.T, lower=True, check_finite=False).T  # R U⁻ᵀ
        if pseudo is not None:
            residual = whitened.T @ ((pseudo - self.smooth[facets]) * weight)  # Bᵀ δ^(1/2) (z − μ_V)
            coefficients = root @ sla.solve_triangular(factor, residual, lower=True, check_finite=False)
            self.smooth += self.basis @ coefficients  # Φ R⁺ R⁺ᵀ Φ_Vᵀ δ (z − μ_V)
        self.root = _lower_triangular(root)  # after the mean: its formula needs R U⁻ᵀ itself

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
            self._variance = _row_norms(self.basis, self.root)
            if self.nugget:
                shrink = self.shrink
                self._variance = shrink**2 * self._variance + self.residual * shrink
        return self._variance.copy()

    def trace(self) -> float:
        """Tr(P) over the mapped facets = Tr(Rᵀ G_w R) + Σ_mapped r u (Eq. 5's quantity)."""
        return _trace(self.root, self._grams[0]) + self._nugget_trace(self.mapped)

    def trace_all(self) -> float:
        """Tr(P) over every facet (``metrics.trace=all``)."""
        if self._grams[1] is None:
            self._grams[1] = _gram(self.basis * self.shrink[:, None]) if self.nugget else _gram(self.basis)
        return _trace(self.root, self._grams[1]) + self._nugget_trace(None)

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
        """:class:`LowRankGain` at full resolution, or :class:`ipp.map.proxy.ProxyGain` on the patch proxy."""
        if self.proxy is not None:
            from ipp.map.proxy import ProxyGain

            return ProxyGain(self, *self.proxy)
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
        self.whitened = _times_root(basis, gmap.root)  # Φ R
        self.reduction = _gram_sandwich(gmap.root, gmap._grams[0])  # H = Rᵀ G_w R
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
            information = _gram(whitened, lower=True)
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
        inner = _gram(whitened.T)  # B Bᵀ (|V|, |V|)
        inner.flat[:: size + 1] += 1.0
        projected = self.projected[rows] * weight[:, None]  # B H
        factor = sla.cho_factor(inner, lower=True, check_finite=False)
        gain = float(np.sum(sla.cho_solve(factor, projected, check_finite=False) * whitened))
        if reweight:  # Φ_V C⁺ Φ_Vᵀ = δ^(−1/2) (I + B Bᵀ)⁻¹ B Bᵀ δ^(−1/2): its diagonal
            solved = sla.cho_solve(factor, whitened, check_finite=False)
            gain += float(shrink @ (np.einsum("ij,ij->i", solved, plain) / weight))
        return gain


def _gram(rows: np.ndarray, lower: bool = False) -> np.ndarray:
    """(K, K) ``rowsᵀ rows`` for ``rows`` (n, K), by BLAS syrk on one triangle, mirrored; ``lower=True``: only
    the lower triangle is valid (for LAPACK routines that read no more)."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.shape[0] == 0:
        return np.zeros((rows.shape[1], rows.shape[1]))
    if lower:
        return dsyrk(1.0, rows, trans=1, lower=1)  # Fortran order, lower triangle
    upper = dsyrk(1.0, rows, trans=1, lower=0)  # Fortran rowsᵀ rows, upper triangle
    return np.triu(upper) + np.triu(upper, 1).T


def _square_root(coef: np.ndarray) -> np.ndarray:
    """Lower-triangular R (K, K) with R Rᵀ = ``coef``: its Cholesky factor when positive definite, else from an
    eigendecomposition with negative round-off clipped (a rank-deficient C, e.g. an exact-rank prior)."""
    symmetric = 0.5 * (coef + coef.T)
    if np.count_nonzero(symmetric - np.diag(np.diagonal(symmetric))) == 0:
        return np.diag(np.sqrt(np.maximum(np.diagonal(symmetric), 0.0)))  # diagonal C: its square root exactly
    try:
        return sla.cholesky(symmetric, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        eigenvalues, vectors = sla.eigh(symmetric, check_finite=False)
        return _lower_triangular(vectors * np.sqrt(np.maximum(eigenvalues, 0.0)))


def _lower_triangular(root: np.ndarray) -> np.ndarray:
    """Lower-triangular L (K, K) with L Lᵀ = ``root`` ``root``ᵀ: Lᵀ is the R of a QR of ``root``ᵀ (orthogonal
    factors cancel), stable where a Cholesky of the product would square the condition number."""
    return np.ascontiguousarray(sla.qr(root.T, mode="r", check_finite=False)[0].T)


def _times_root(rows: np.ndarray, root: np.ndarray) -> np.ndarray:
    """``rows`` (n, K) @ ``root`` (K, K, lower triangular), C-ordered: BLAS trmm as Rᵀ rowsᵀ on the transposed
    (Fortran) view, no copy of ``rows``."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return dtrmm(1.0, root, rows.T, side=0, lower=1, trans_a=1).T


def _trace(root: np.ndarray, gram: np.ndarray) -> float:
    """Tr(R Rᵀ G) = Σ (G R) ∘ R."""
    return float(np.sum((gram @ root) * root))


def _gram_sandwich(root: np.ndarray, gram: np.ndarray) -> np.ndarray:
    """Rᵀ G R (K, K), exactly symmetric."""
    sandwich = root.T @ (gram @ root)
    return 0.5 * (sandwich + sandwich.T)


ROW_BLOCK = 8192  # rows of Φ per block of the variance: a (block, K) temporary instead of (F, K)


def _row_norms(basis: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(F,) Σ_k (Φ R)_ik², block by block."""
    out = np.empty(len(basis))
    for start in range(0, len(basis), ROW_BLOCK):
        block = _times_root(basis[start:start + ROW_BLOCK], root)
        out[start:start + ROW_BLOCK] = np.einsum("ij,ij->i", block, block)
    return out
