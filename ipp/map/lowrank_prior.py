"""The prior a ``map=lowrank`` map starts from (:class:`ipp.priors.LowRankPrior`): its rank K (the rank rule),
its basis (Laplace–Beltrami, Nyström or truncated eigenvectors) and its nugget r_i = k(i, i) − (Φ C Φᵀ)_ii
(the predictive-process correction of Finley et al. 2009; :mod:`ipp.map.lowrank` has the map that fuses
with it), and, for ``map.planning=proxy``, the patch proxy's labels and rows (:mod:`ipp.map.proxy`)."""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np

from ipp import priors
from ipp.map.proxy import patch_labels, patch_rows
from ipp.map.square_root import row_norms, square_root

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

    K = ``settings.rank``, or :func:`rank_rule` of the scene's area and the prior's length scale (and ν) —
    for ``prior=lbmatern`` at least its E = ``eigenpairs``, which it computes anyway, so the map is the configured
    prior exactly (issue 24 item 12: an independent nugget cannot stand in for the E − K dropped eigenpairs, whose
    correlation spans metres: the slow ``tests/test_nugget.py`` flight prints what it costs); K >= F (>= V − 2
    for lbmatern's eigenpairs) is exact. ``prior=lbmatern``: its Laplace–Beltrami basis
    (:func:`ipp.priors.lbmatern_lowrank`, the ``eigenpairs`` setting replaced by K); ``prior=mgp``: Nyström on K
    landmarks (:func:`ipp.priors.mgp_nystrom`), or, when K >= F, the dense mGP prior's eigenvectors; any other
    prior: ``dense()`` (within the dense size limit) and its K leading eigenvectors
    (:func:`ipp.priors.truncated`).

    Each carries its nugget (module docstring) r = k(i, i) − diag(Φ C Φᵀ) for k the configured prior:
    lbmatern's E = ``eigenpairs`` (K eigenpairs if more) normalised as :func:`ipp.priors.lbmatern`, its basis
    the first K of them (so E eigenpairs are computed when K < E), r their tail; mgp's σ² (Nyström's
    shortfall, the classical FITC); any other the dense prior's diagonal."""
    name = target.rsplit(".", 1)[-1]
    settings_of = {key: value for key, value in params.items() if key != "_target_"}
    lengthscale = float(settings_of.get("lengthscale", priors.LENGTHSCALE))
    nu = float(settings_of.get("nu", 1.5))
    rule = settings.rank is None
    rank = rank_rule(float(scene.areas.sum()), lengthscale, nu, settings.tolerance) if rule else int(settings.rank)
    if name == "lbmatern":
        eigenpairs = int(settings_of.pop("eigenpairs", inspect.signature(priors.lbmatern).parameters[
            "eigenpairs"].default))
        if rule:  # never drop eigenpairs computed anyway: K >= E is the configured prior exactly, no nugget
            rank = max(rank, eigenpairs)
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
        labels = patch_labels(scene.centers, scene.normals, scene.areas, settings.patches)
        made = dataclasses.replace(made, proxy=(labels, patch_rows(labels, scene.areas, made.basis)))
        made.info["patches"] = int(labels.max()) + 1
    return made


RESIDUAL_RTOL = 1e-10
"""A nugget r_i below this fraction of k(i, i) is round-off of an exact basis (rank >= F), set to 0."""


def _basis_variance(made) -> np.ndarray:
    """(F,) diag(Φ C Φᵀ) of a :class:`ipp.priors.LowRankPrior`."""
    return row_norms(made.basis, square_root(made.coef))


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
    if name not in BASIS_PRIORS and n_facets > priors.MAX_FACETS:
        raise ValueError(f"map=lowrank prior={name}: {n_facets} facets, expected at most {priors.MAX_FACETS} "
                         "(this prior exists only as an F×F matrix, truncated to the basis); use prior=lbmatern or "
                         "prior=mgp")
