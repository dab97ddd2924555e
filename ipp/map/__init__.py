"""The surface map (paper §IV-B): one interface, two backends (config group ``map=dense|lowrank``).

Every consumer (the mission, the planners' objective, the sweep's records and health check, the benchmarks)
uses only this interface, so a backend is a config switch:

- attributes ``mean`` (F,) posterior mean and ``mapped`` (F,) bool (the facets the metrics count);
- ``variance`` (F,) marginal variances (snapshots, NLL);
- ``fuse(facets, values, noise_var)`` (Eq. 3–4, in place) and ``fuse_covariance(facets, noise_var)`` (Eq. 4);
- ``copy()``; ``trace()`` Tr(P) over mapped facets (Eq. 5's quantity), ``trace_all()`` over every facet;
  ``rmse(truth)``, ``nll(truth)``;
- ``information_gain()`` → a callable ``gain(facets, noise_var) -> float``, Tr_m(P⁻) − Tr_m(P⁺) of a batch
  of readings on the map as it is now (what :class:`ipp.planners.base.Objective` scores, Eq. 5);
- ``health()`` → the dict a trial records about its final map (``covariance_ok`` and diagnostics).
- ``fingerprint()`` → a cheap exact digest of the state that defines the distribution (:mod:`ipp.guard`).

Backends: :class:`ipp.map.dense.GaussianMap` (``map=dense``, the paper's: an F×F covariance, up to
:data:`ipp.map.dense.MAX_FACETS` facets) and :class:`ipp.map.lowrank.LowRankMap` (``map=lowrank``:
P = Φ C Φᵀ in a K-dimensional basis, nothing F×F). :func:`build_prior` makes the prior a backend needs from
the configured prior, :func:`from_prior` the map from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ipp.map.dense import MAX_FACETS, PSD_TOLERANCE, GaussianMap, InformationGain, covariance_health, merge_repeats

__all__ = ["BACKENDS", "MAX_FACETS", "PLANNING", "PSD_TOLERANCE", "GaussianMap", "InformationGain", "MapSettings",
           "SurfaceMap", "build_prior", "covariance_health", "from_prior", "information_gain", "merge_repeats"]

BACKENDS = ("dense", "lowrank")
"""``map.kind``: ``dense`` the F×F covariance (paper), ``lowrank`` P = Φ C Φᵀ (:mod:`ipp.map.lowrank`)."""
PLANNING = ("full", "proxy")
"""``map.planning``: the objective scores candidates on every facet (``full``, the paper's) or on a coarse
patch proxy of the mesh (``proxy``, low-rank only: :mod:`ipp.map.proxy`)."""
RANK_TOLERANCE = 1e-3
"""``map.tolerance``: the rank rule's spectral cut, S(λ_cut) / S(0) (:func:`ipp.map.lowrank_prior.rank_rule`)."""
PATCHES = 2000
"""``map.patches``: facets clustered into at most this many patches for ``map.planning=proxy``."""


class SurfaceMap(Protocol):
    """What every map backend provides (see the module docstring)."""

    mean: np.ndarray
    mapped: np.ndarray

    @property
    def variance(self) -> np.ndarray: ...
    def fuse(self, facets, values, noise_var) -> None: ...
    def fuse_covariance(self, facets, noise_var) -> None: ...
    def copy(self) -> SurfaceMap: ...
    def trace(self) -> float: ...
    def trace_all(self) -> float: ...
    def rmse(self, truth: np.ndarray) -> float: ...
    def nll(self, truth: np.ndarray) -> float: ...
    def information_gain(self) -> Callable[[np.ndarray, np.ndarray], float]: ...
    def health(self) -> dict: ...
    def fingerprint(self) -> tuple: ...  # ipp.guard: compared before and after a planner's plan()


@dataclass(frozen=True)
class MapSettings:
    """The ``map`` config group (``conf/map/{dense,lowrank}.yaml``), validated.

    ``kind`` (:data:`BACKENDS`); low-rank only: ``rank`` K basis functions (None: the rule of
    :func:`ipp.map.lowrank_prior.rank_rule` from the scene's area and the prior's length scale, for
    ``prior=lbmatern`` at least its ``eigenpairs``; K >= F is exact),
    ``tolerance`` the rule's spectral cut, ``planning`` (:data:`PLANNING`; None: ``full`` for the dense map,
    ``proxy`` for the low-rank one, whose reason is large meshes) and ``patches`` (the proxy's size).
    """

    kind: str = "dense"
    rank: int | None = None
    tolerance: float = RANK_TOLERANCE
    planning: str | None = None
    patches: int = PATCHES

    def __post_init__(self):
        if self.planning is None:
            object.__setattr__(self, "planning", "proxy" if self.kind == "lowrank" else "full")
        if self.kind not in BACKENDS:
            raise ValueError(f"map.kind={self.kind!r}, expected one of {', '.join(BACKENDS)}")
        if self.rank is not None and (isinstance(self.rank, bool) or not isinstance(self.rank, int | np.integer)
                                      or self.rank < 1):
            raise ValueError(f"map.rank={self.rank!r}, expected a positive integer or null (the rank rule)")
        if isinstance(self.tolerance, bool) or not (0 < float(self.tolerance) < 1):
            raise ValueError(f"map.tolerance={self.tolerance!r}, expected a number in (0, 1)")
        if self.planning not in PLANNING:
            raise ValueError(f"map.planning={self.planning!r}, expected one of {', '.join(PLANNING)}")
        if self.planning == "proxy" and self.kind != "lowrank":
            raise ValueError("map.planning=proxy needs map=lowrank (the proxy scores gains in the low-rank basis)")
        if isinstance(self.patches, bool) or not isinstance(self.patches, int | np.integer) or self.patches < 1:
            raise ValueError(f"map.patches={self.patches!r}, expected a positive integer")


def build_prior(settings: MapSettings, scene, dense: Callable[[], object], target: str, params: dict, cache=None):
    """The prior the ``settings.kind`` backend starts from.

    ``dense()`` builds the configured prior as an F×F :class:`ipp.priors.Prior` (what ``map=dense`` uses,
    refused above :data:`MAX_FACETS` before anything is computed); ``target`` is the prior's ``_target_``
    and ``params`` its settings, from which ``map=lowrank`` builds a :class:`ipp.priors.LowRankPrior`
    without forming F×F (:func:`ipp.map.lowrank_prior.prior`)."""
    if settings.kind == "dense":
        from ipp.map.dense import check_dense_size

        check_dense_size(scene.n_facets)
        return dense()
    from ipp.map import lowrank_prior

    return lowrank_prior.prior(settings, scene, dense, target, params, cache)


def from_prior(prior, mapped: np.ndarray | None = None) -> SurfaceMap:
    """The map of the backend ``prior`` is for: a dense :class:`ipp.priors.Prior` gives a
    :class:`GaussianMap`, a :class:`ipp.priors.LowRankPrior` a :class:`ipp.map.lowrank.LowRankMap`."""
    if getattr(prior, "basis", None) is not None:
        from ipp.map.lowrank import LowRankMap

        return LowRankMap.from_prior(prior, mapped)
    return GaussianMap.from_prior(prior, mapped)


def information_gain(gmap: SurfaceMap) -> Callable[[np.ndarray, np.ndarray], float]:
    """The fast information gain (Eq. 5) of ``gmap``'s backend on the map as it is now."""
    return gmap.information_gain()
