"""Prior covariances of the surface map, each (F, F) over all facets of a scene (paper §IV-B, §V-B).

- :func:`mgp`: geodesic Matérn 3/2 (paper Eq. 1). A kernel of geodesic distances is not positive definite
  in general (Feragen et al., CVPR 2015), so the matrix is repaired to the nearest PSD matrix (Frobenius
  norm: negative eigenvalues clipped to zero, Higham 1988) and the repair is reported.
- :func:`identity` and :func:`spd`: the paper's uncorrelated and randomly correlated baselines, scaled to
  exactly the trace of the scene's mGP prior with the same hyperparameters (read from a small cache entry
  beside the mGP prior's, so a baseline after an mGP run repeats neither the geodesics nor the repair).
  ``spd(method="wishart")`` (default) is a Wishart draw; ``method="authors"`` the authors' code's
  ``(U + Uᵀ)/2 + n·I``, diagonally dominant.
- :func:`matern_euclidean`: Matérn 3/2 on straight-line distances between facet centres (what the authors
  ran for the 747), positive definite by construction in R³.
- :func:`lbmatern`: a Matérn GP on the manifold from Laplace–Beltrami eigenpairs (Borovitskiy et al.,
  NeurIPS 2020), positive semi-definite by construction.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import robust_laplacian
import scipy.linalg as sla
import scipy.sparse.linalg as spla
import scipy.spatial.distance as ssd

from ipp.cache import cached, code_key, content_hash
from ipp.geodesic import facet_distances, geodesic_key, resolve_method
from ipp.scenes import Scene

# The one definition of each default; conf/prior/*.yaml carries the same decimals (tests/test_defaults.py).
VARIANCE = float(np.exp(0.3) ** 2)  # σ_f² = 1.822118800390509, the authors' log-hyperparameter 0.3
LENGTHSCALE = float(np.exp(1.3))  # l = 3.6692966676192444 m, the authors' log-hyperparameter 1.3
MEAN = 0.5  # constant prior mean of a field normalised to [0, 1]
MGP_VERSION = code_key(__name__)  # the code computing this module's entries (ipp.cache.code_key): in their keys
SPD_METHODS = ("wishart", "authors")  # how spd draws its matrix
EUCLIDEAN_VERSION = code_key(__name__)  # part of the key of matern_euclidean's min-eigenvalue entry, likewise
MAX_FACETS = 20_000
"""Most facets of an F×F covariance, a dense prior's or the dense map's (``map=dense``, :mod:`ipp.map.dense`,
which re-exports it): 3.2 GB at 20k facets, and the dense map's planner keeps two (P and P W P);
``map=lowrank`` forms nothing F×F and has no such limit. Its home is here, upstream of the maps built from
a prior, so that this module needs nothing of ``ipp.map``."""
PSD_RTOL = 1e-10
"""An eigenvalue of a kernel that is PSD in theory may be negative by round-off up to about this times the
largest; below that :func:`matern_euclidean` raises instead of using a matrix that is not PSD."""


@dataclass(frozen=True, eq=False)
class Prior:
    """A prior of the map: ``mean`` (F,), ``cov`` (F, F) PSD, and how far it was from PSD.

    ``min_eigenvalue`` is the smallest eigenvalue before repair (None where it is not computed: a random
    SPD draw, whose eigendecomposition would cost more than the draw) and ``correction`` the Frobenius
    norm of the repair (0 when none was needed); both go into the run metadata.
    """

    name: str
    mean: np.ndarray
    cov: np.ndarray
    min_eigenvalue: float | None
    correction: float

    @property
    def trace(self) -> float:
        return float(np.trace(self.cov))


def matern32(distances: np.ndarray, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE):
    """Paper Eq. 1: ``σ_f² (1 + √3 d / l) exp(−√3 d / l)`` for distances of any shape (inf gives 0)."""
    scaled = np.sqrt(3.0) * np.asarray(distances, dtype=np.float64) / lengthscale
    with np.errstate(invalid="ignore"):  # inf * exp(-inf) for disconnected parts: no correlation
        kernel = variance * (1.0 + scaled) * np.exp(-scaled)
    return np.where(np.isinf(scaled), 0.0, kernel)


def nearest_psd(matrix: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Nearest symmetric PSD matrix in Frobenius norm (negative eigenvalues clipped to zero).

    Returns ``(repaired (F, F), min eigenvalue before, Frobenius norm of the correction)``.
    """
    symmetric = 0.5 * (matrix + matrix.T)
    eigenvalues, vectors = sla.eigh(symmetric, overwrite_a=True, check_finite=False)
    negative = eigenvalues < 0
    if not negative.any():
        return 0.5 * (matrix + matrix.T), float(eigenvalues[0]), 0.0
    repaired = (vectors * np.maximum(eigenvalues, 0.0)) @ vectors.T
    repaired = 0.5 * (repaired + repaired.T)
    return repaired, float(eigenvalues[0]), float(np.sqrt(np.sum(eigenvalues[negative] ** 2)))


def check_dense_size(n_facets: int) -> None:
    """Raise a one-line ValueError if ``n_facets`` is more than the dense backend takes (:data:`MAX_FACETS`)."""
    if n_facets > MAX_FACETS:
        raise ValueError(f"map=dense: {n_facets} facets, expected at most {MAX_FACETS} (the covariance is dense "
                         "F×F); use map=lowrank")


def _check_hyper(name: str, variance: float, lengthscale: float, scene: Scene | None = None) -> None:
    """Raise a one-line ValueError for a bad hyperparameter, or for a ``scene`` too big for an F×F prior (the
    dense map's limit, checked before anything F×F is computed; ``map=lowrank`` builds its own priors)."""
    for label, value in (("variance", variance), ("lengthscale", lengthscale)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: {label}={value!r}, expected a positive number")
    if scene is not None:  # last: pre-flight's stand-in scene stops the call at its first use
        check_dense_size(scene.n_facets)


def _constant_mean(scene: Scene, mean: float) -> np.ndarray:
    return np.full(scene.n_facets, float(mean))


def _mgp_key(scene: Scene, variance: float, lengthscale: float, geodesic_method: str = "auto") -> str:
    """Key of the mGP entries: what they depend on, the geometry and geodesic method (through the geodesics'
    key) and the hyperparameters, not the mapped mask nor a hash of the F×F distances."""
    return content_hash(MGP_VERSION, geodesic_key(scene, geodesic_method), float(variance), float(lengthscale))


def _mgp_entry(scene: Scene, variance: float, lengthscale: float, key: str, cache,
               geodesic_method: str = "auto") -> dict[str, np.ndarray]:
    """The cached repaired mGP covariance (the geodesics and the eigendecomposition run only on a miss)."""
    def compute():
        distances = facet_distances(scene, cache=cache, method=geodesic_method)
        repaired, min_eig, correction = nearest_psd(matern32(distances, variance, lengthscale))
        return {"cov": repaired, "min_eigenvalue": min_eig, "correction": correction}

    return cached("prior", key, compute, directory=cache, keys=("cov", "min_eigenvalue", "correction"),
                  size=scene.n_facets)


def _trace_entry(key: str, trace, cache) -> float:
    """The mGP trace under ``key``: a scalar entry of its own, so reading it loads no F×F matrix; ``trace``
    () -> float computes it on a miss."""
    return float(cached("prior-trace", key, lambda: {"trace": np.float64(trace())}, directory=cache,
                        keys=("trace",))["trace"])


def mgp(scene: Scene, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE, mean: float = MEAN,
        cache=None, geodesic_method: str = "auto") -> Prior:
    """Geodesic Matérn 3/2 prior (paper Eq. 1) on facet-centre geodesic distances, repaired to PSD.

    The repaired matrix is cached on disk (its eigendecomposition is the costly part), and its trace beside
    it for :func:`identity` and :func:`spd`. ``geodesic_method`` (``geodesic.method``: exact | heat | auto,
    :func:`ipp.geodesic.resolve_method`) computes d_g.
    """
    resolve_method(geodesic_method, 1)  # a bad method is named before anything is computed
    _check_hyper("mgp", variance, lengthscale, scene)
    key = _mgp_key(scene, variance, lengthscale, geodesic_method)
    entry = _mgp_entry(scene, variance, lengthscale, key, cache, geodesic_method)
    prior = Prior("mgp", _constant_mean(scene, mean), entry["cov"], float(entry["min_eigenvalue"]),
                  float(entry["correction"]))
    _trace_entry(key, lambda: prior.trace, cache)
    return prior


def mgp_trace(scene: Scene, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE, cache=None,
              geodesic_method: str = "auto") -> float:
    """Tr of the scene's mGP prior with these hyperparameters and ``geodesic_method`` (§V-B), from its scalar
    cache entry; on a miss from the cached mGP covariance, built (geodesics, PSD repair) only if that is missing
    too. The repair changes the trace, so it depends on the geodesics, not only on ``F · variance``."""
    resolve_method(geodesic_method, 1)
    _check_hyper("mgp", variance, lengthscale, scene)
    key = _mgp_key(scene, variance, lengthscale, geodesic_method)
    return _trace_entry(key, lambda: np.trace(_mgp_entry(scene, variance, lengthscale, key, cache,
                                                         geodesic_method)["cov"]), cache)


def _target_trace(name: str, scene: Scene, trace: float | None, variance: float, lengthscale: float,
                  cache, geodesic_method: str) -> float:
    """The trace to match: given, or that of the scene's mGP prior with ``variance``, ``lengthscale`` and
    ``geodesic_method``."""
    _check_hyper(name, variance, lengthscale)  # also when a trace is given: a bad setting is never silent
    resolve_method(geodesic_method, 1)
    if trace is not None and (isinstance(trace, bool) or not (np.isfinite(trace) and trace > 0)):
        raise ValueError(f"{name}: trace={trace!r}, expected a positive number")
    _check_hyper(name, variance, lengthscale, scene)  # the scene's size last: pre-flight's stand-in stops here
    if trace is None:
        return mgp_trace(scene, variance, lengthscale, cache=cache, geodesic_method=geodesic_method)
    return float(trace)


def identity(scene: Scene, trace: float | None = None, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE,
             mean: float = MEAN, cache=None, geodesic_method: str = "auto") -> Prior:
    """Uncorrelated prior ``(Tr / F) I`` (paper §V-B, "identity"), ``Tr`` = ``trace`` or by default that of
    the mGP prior with ``variance``, ``lengthscale`` and ``geodesic_method`` (:func:`mgp_trace`)."""
    level = _target_trace("identity", scene, trace, variance, lengthscale, cache, geodesic_method) / scene.n_facets
    return Prior("identity", _constant_mean(scene, mean), np.eye(scene.n_facets) * level, level, 0.0)


def spd(scene: Scene, rng: np.random.Generator, trace: float | None = None, dof: int | None = None,
        method: str = "wishart", variance: float = VARIANCE, lengthscale: float = LENGTHSCALE, mean: float = MEAN,
        cache=None, geodesic_method: str = "auto") -> Prior:
    """Random SPD prior (paper §V-B, "random SPD") with the trace ``trace``, by default that of the mGP
    prior with ``variance``, ``lengthscale`` and ``geodesic_method`` (:func:`mgp_trace`). ``method`` (one of
    ``SPD_METHODS``):

    - ``"wishart"`` (default): a Wishart draw ``G Gᵀ`` with ``G`` (F, dof) standard normal from ``rng``
      (default dof = F): random correlations of typical size 1/√dof between all facet pairs, unrelated to
      the geometry. Positive definite almost surely for dof >= F (rank dof below).
    - ``"authors"``: the authors' code, ``(U + Uᵀ)/2 + F·I`` with ``U`` (F, F) uniform on [0, 1) from
      ``rng``, then scaled to the trace: every off-diagonal entry (in [0, 1) before scaling, mean 0.5) is
      below 1 and the diagonal at least F, so the matrix is strictly diagonally dominant, hence positive
      definite (Gershgorin) — about ``(Tr/F)·I`` plus a weak constant mode. ``dof`` does not apply.

    No eigenvalue is computed for either: ``min_eigenvalue`` is None.
    """
    if not isinstance(method, str) or method not in SPD_METHODS:
        raise ValueError(f"spd: method={method!r}, expected one of {', '.join(SPD_METHODS)}")
    if dof is not None and (isinstance(dof, bool) or not dof >= 1):  # before the trace, which may cost an mGP
        raise ValueError(f"spd: dof={dof!r}, expected a positive integer")
    if dof is not None and method == "authors":
        raise ValueError(f"spd: dof={dof!r} with method='authors', expected dof=None (only the Wishart draw has one)")
    target = _target_trace("spd", scene, trace, variance, lengthscale, cache, geodesic_method)
    n = scene.n_facets
    if method == "wishart":
        dof = n if dof is None else int(dof)
        factor = rng.standard_normal((n, dof))
        cov = factor @ factor.T
        cov = 0.5 * (cov + cov.T)  # exactly symmetric despite the product's round-off
    else:
        uniform = rng.uniform(0.0, 1.0, (n, n))
        cov = 0.5 * (uniform + uniform.T)
        cov[np.diag_indices(n)] += n
    cov *= target / np.trace(cov)
    return Prior("spd", _constant_mean(scene, mean), cov, None, 0.0)


def matern_euclidean(scene: Scene, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE, mean: float = MEAN,
                     cache=None) -> Prior:
    """Matérn 3/2 (paper Eq. 1, :func:`matern32`) on straight-line distances between facet centres (F, F):
    the prior the authors ran for the 747 (no geodesic run of it exists). Same hyperparameters and mean as
    :func:`mgp`; its trace is exactly ``F · variance``.

    Matérn 3/2 is a positive definite kernel on R^d for every d, so no repair is made (``correction`` 0).
    ``min_eigenvalue`` is the matrix's smallest eigenvalue (``eigvalsh``, computed once per geometry and
    hyperparameters and kept as a scalar cache entry; the F×F matrix itself is cheaper to rebuild than to
    load, so it is not cached); one below ``-PSD_RTOL · F · variance`` (beyond round-off) raises.
    """
    _check_hyper("matern_euclidean", variance, lengthscale, scene)
    centers = scene.centers
    cov = matern32(ssd.squareform(ssd.pdist(centers)), variance, lengthscale)
    cov = 0.5 * (cov + cov.T)
    key = content_hash(EUCLIDEAN_VERSION, scene.geometry_key, float(variance), float(lengthscale))
    entry = cached("prior-min-eig", key, lambda: {"min_eigenvalue": np.float64(
        sla.eigvalsh(cov, subset_by_index=[0, 0], check_finite=False)[0])}, directory=cache, keys=("min_eigenvalue",),
        size=scene.n_facets)
    min_eig = float(entry["min_eigenvalue"])
    if min_eig < -PSD_RTOL * scene.n_facets * variance:
        raise ValueError(f"matern_euclidean: min eigenvalue {min_eig!r} of scene {scene.name!r}, expected >= "
                         f"{-PSD_RTOL * scene.n_facets * variance:.3g} (a Euclidean Matérn is PSD up to round-off)")
    return Prior("matern_euclidean", _constant_mean(scene, mean), cov, min_eig, 0.0)


LANCZOS_START_SEED = 20210309
"""Seed of the fixed Lanczos start vector of :func:`laplace_beltrami` (a scene precomputation: the same for every
trial, so not drawn from a trial's streams)."""


def laplace_beltrami(scene: Scene, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` smallest Laplace–Beltrami eigenpairs, eigenfunctions evaluated at facet centres.

    Solves ``L φ = λ M φ`` (cotangent stiffness and lumped mass of robust-laplacian on the vertices) by
    shift-invert Lanczos; φ is M-orthonormal, and linear finite elements give a facet centre the mean of
    its three vertices. Returns ``(eigenvalues (count,), eigenfunctions (F, count))``.
    """
    stiffness, mass = robust_laplacian.mesh_laplacian(scene.vertices, scene.faces)
    count = min(count, len(scene.vertices) - 2)
    # A small negative shift: L is singular (constants), so shift-invert at exactly 0 would fail. 1.5 count
    # Lanczos vectors instead of ARPACK's 2 count: the orthogonalisation (∝ n · ncv²) dominates at hundreds of
    # eigenpairs, and 1.5 took 0.75× the time of 2 for 704 pairs of a 20k-facet airliner (same eigenpairs to 1e-9).
    lanczos = min(len(scene.vertices), max(int(1.5 * count) + 1, 20))
    # ARPACK's own start vector comes from a seed it keeps between calls (the eigenpairs then depend on what this
    # process computed before: a member of a degenerate cluster was missed in one run of the same test); a fixed
    # start vector makes them a function of the mesh alone. It is not an eigenvector (unlike the constants).
    start = np.random.default_rng(LANCZOS_START_SEED).standard_normal(len(scene.vertices))
    eigenvalues, vectors = spla.eigsh(stiffness, k=count, M=mass, sigma=-1e-3, which="LM", ncv=lanczos, v0=start)
    order = np.argsort(eigenvalues)
    return np.maximum(eigenvalues[order], 0.0), vectors[:, order][scene.faces].mean(axis=1)


def lbmatern(scene: Scene, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE, nu: float = 1.5,
             eigenpairs: int = 500, mean: float = MEAN, cache=None) -> Prior:
    """Intrinsic Matérn prior from Laplace–Beltrami eigenpairs (Borovitskiy et al. 2020, Eq. 6 with d = 2).

    ``K = Φ diag(S) Φᵀ`` with spectral weights ``S(λ) = (2ν/l² + λ)^(−ν−1)``, scaled so the mean facet
    variance is ``variance``. PSD by construction (a sum of outer products with positive weights), of rank
    ``eigenpairs``; no repair is needed.
    """
    _check_hyper("lbmatern", variance, lengthscale)
    if not nu > 0:
        raise ValueError(f"lbmatern: nu={nu!r}, expected a positive smoothness")
    if isinstance(eigenpairs, bool) or not isinstance(eigenpairs, (int, np.integer)) or eigenpairs < 1:
        raise ValueError(f"lbmatern: eigenpairs={eigenpairs!r}, expected a positive integer")
    _check_hyper("lbmatern", variance, lengthscale, scene)  # the scene's size last: pre-flight's stand-in stops here

    def compute():
        eigenvalues, functions = laplace_beltrami(scene, eigenpairs)
        weighted = functions * np.sqrt((2 * nu / lengthscale**2 + eigenvalues) ** (-nu - 1.0))
        cov = weighted @ weighted.T
        cov *= variance * scene.n_facets / np.trace(cov)
        return {"cov": 0.5 * (cov + cov.T)}

    key = content_hash("lbmatern", MGP_VERSION, scene.geometry_key, variance, lengthscale, nu,
                       eigenpairs)  # geometry only
    entry = cached("prior", key, compute, directory=cache, keys=("cov",), size=scene.n_facets)
    return Prior("lbmatern", _constant_mean(scene, mean), entry["cov"], 0.0, 0.0)


# -- low-rank priors (map=lowrank, ipp.map.lowrank): P = Φ C Φᵀ, nothing F×F ---------------------------------


@dataclass(frozen=True, eq=False)
class LowRankPrior:
    """A prior in a K-dimensional basis: ``mean`` (F,), ``basis`` Φ (F, K), ``coef`` C (K, K) PSD, so that
    ``P = Φ C Φᵀ`` (never formed), and, for ``map.planning=proxy``, ``proxy`` (:mod:`ipp.map.proxy`).
    ``info`` is what the trial metadata records (``map``): the basis, the rank, how it was chosen and
    ``captured``, the fraction of the full prior's trace the basis holds (its truncation error is
    ``1 − captured``). ``min_eigenvalue`` / ``correction`` as :class:`Prior`'s. ``residual`` (F,): the prior
    variance the basis does not hold, k(i, i) − (Φ C Φᵀ)_ii (the predictive-process nugget of
    :mod:`ipp.map.lowrank`; None: none)."""

    name: str
    mean: np.ndarray
    basis: np.ndarray
    coef: np.ndarray
    min_eigenvalue: float | None
    correction: float
    info: dict
    proxy: tuple[np.ndarray, np.ndarray] | None = None  # map.planning=proxy: patch labels (F,), rows (P, K)
    residual: np.ndarray | None = None  # (F,) k(i, i) − (Φ C Φᵀ)_ii, set by ipp.map.lowrank_prior.prior

    @property
    def trace(self) -> float:
        """Tr(Φ C Φᵀ) = Tr(C ΦᵀΦ), O(F K²)."""
        return float(np.sum(self.coef * (self.basis.T @ self.basis)))


def lbmatern_spectrum(eigenvalues: np.ndarray, lengthscale: float, nu: float) -> np.ndarray:
    """Borovitskiy et al. 2020, Eq. 6 with d = 2, unnormalised: ``S(λ) = (2ν/l² + λ)^(−ν−1)`` (K,)."""
    return (2 * nu / lengthscale**2 + np.asarray(eigenvalues, dtype=np.float64)) ** (-nu - 1.0)


def lbmatern_lowrank(scene: Scene, rank: int, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE,
                     nu: float = 1.5, mean: float = MEAN, cache=None) -> LowRankPrior:
    """:func:`lbmatern` with ``eigenpairs=rank``, in its own basis: Φ the ``rank`` Laplace–Beltrami
    eigenfunctions at the facet centres (F, K), C = diag(S(λ)) scaled so that the mean facet variance is
    ``variance`` — exactly the matrix ``lbmatern(scene, eigenpairs=rank)`` forms, but never formed.

    ``captured`` is an estimate of the fraction of the infinite-rank Matérn's trace the K eigenpairs hold:
    Σ_k S(λ_k) over Σ_k S(λ_k) plus Weyl's tail ``(A / 4π) ∫_{λ_K}^∞ S(λ) dλ = (A / 4π) (2ν/l² + λ_K)^(−ν) / ν``
    (A the mesh area, Weyl's law N(λ) ≈ A λ / 4π for a surface)."""
    _check_hyper("lbmatern", variance, lengthscale)
    if not nu > 0:
        raise ValueError(f"lbmatern: nu={nu!r}, expected a positive smoothness")
    if isinstance(rank, bool) or not isinstance(rank, (int, np.integer)) or rank < 1:
        raise ValueError(f"lbmatern: rank={rank!r}, expected a positive integer")

    def compute():
        eigenvalues, functions = laplace_beltrami(scene, int(rank))
        return {"eigenvalues": eigenvalues, "functions": functions}

    key = content_hash("lbmatern-basis", MGP_VERSION, scene.geometry_key,
                       int(rank))  # geometry only: hyperparameters are C
    entry = cached("prior-basis", key, compute, directory=cache, keys=("eigenvalues", "functions"),
                   size=scene.n_facets, variant="laplace_beltrami", rank=int(rank))
    eigenvalues, functions = np.asarray(entry["eigenvalues"]), np.asarray(entry["functions"], dtype=np.float64)
    weights = lbmatern_spectrum(eigenvalues, lengthscale, nu)
    norms = np.einsum("ij,ij->j", functions, functions)  # Σ_i φ_k(x_i)²
    scale = variance * scene.n_facets / float(weights @ norms)
    area = float(scene.areas.sum())
    tail = area / (4 * np.pi) * (2 * nu / lengthscale**2 + eigenvalues[-1]) ** (-nu) / nu
    captured = float(weights.sum() / (weights.sum() + tail))
    info = {"kind": "lowrank", "basis": "laplace_beltrami", "rank": len(eigenvalues), "captured": captured,
            "captured_estimate": "Weyl tail", "max_eigenvalue": float(eigenvalues[-1])}
    return LowRankPrior("lbmatern", _constant_mean(scene, mean), functions, np.diag(weights * scale), 0.0, 0.0, info)


def farthest_points(points: np.ndarray, count: int) -> np.ndarray:
    """(count,) indices of ``points`` (N, 3) by farthest-point sampling from point 0: each next one the
    farthest (Euclidean) from those chosen, so landmarks cover the surface evenly. Deterministic."""
    count = min(int(count), len(points))
    chosen = np.empty(count, dtype=np.int64)
    chosen[0] = 0
    nearest = np.linalg.norm(points - points[0], axis=1)
    for i in range(1, count):
        chosen[i] = int(np.argmax(nearest))
        np.minimum(nearest, np.linalg.norm(points - points[chosen[i]], axis=1), out=nearest)
    return chosen


def mgp_nystrom(scene: Scene, landmarks: int, variance: float = VARIANCE, lengthscale: float = LENGTHSCALE,
                mean: float = MEAN, cache=None, geodesic_method: str = "auto") -> LowRankPrior:
    """The geodesic Matérn 3/2 prior (Eq. 1) at scale, by Nyström on ``landmarks`` facets (L): chosen by
    farthest-point sampling of the facet centres, geodesic distances from them only (L rows,
    :func:`ipp.geodesic.distances_from`; the heat method above 4000 facets), then

        Φ = K_FL U Λ^(−1/2)  (F, K),  C = I,   K_LL = U Λ Uᵀ,

    keeping the eigenpairs of K_LL above ``PSD_RTOL · λ_max``: the kernel is not PD on a surface in general,
    so its negative eigenvalues are dropped (the landmark-level nearest-PSD repair; ``min_eigenvalue`` and
    ``correction`` report it as :func:`mgp` does). Φ Φᵀ equals the kernel on the landmarks and interpolates
    it elsewhere. ``captured`` = Tr(Φ Φᵀ) / (F σ²), exact: the kernel's diagonal is σ²."""
    from ipp.geodesic import distances_from

    _check_hyper("mgp", variance, lengthscale)
    if isinstance(landmarks, bool) or not isinstance(landmarks, (int, np.integer)) or landmarks < 1:
        raise ValueError(f"mgp: landmarks={landmarks!r}, expected a positive integer")
    chosen = farthest_points(scene.centers, int(landmarks))

    def compute():
        return {"distances": distances_from(scene, chosen, method=geodesic_method).astype(np.float32)}

    key = content_hash("mgp-landmarks", MGP_VERSION, geodesic_key(scene, geodesic_method), chosen.tobytes())
    distances = np.asarray(cached("prior-basis", key, compute, directory=cache, keys=("distances",),
                                  size=scene.n_facets, variant="nystrom", rank=len(chosen))["distances"],
                           dtype=np.float64)  # (L, F)
    cross = matern32(distances.T, variance, lengthscale)  # K_FL (F, L)
    inner = cross[chosen]
    eigenvalues, vectors = sla.eigh(0.5 * (inner + inner.T), check_finite=False)
    keep = eigenvalues > PSD_RTOL * eigenvalues[-1]
    basis = cross @ (vectors[:, keep] / np.sqrt(eigenvalues[keep]))
    negative = eigenvalues[eigenvalues < 0]
    captured = float(np.einsum("ij,ij->", basis, basis) / (scene.n_facets * variance))
    info = {"kind": "lowrank", "basis": "nystrom", "rank": int(keep.sum()), "landmarks": len(chosen),
            "captured": captured, "geodesic_method": geodesic_method}
    return LowRankPrior("mgp", _constant_mean(scene, mean), basis, np.eye(basis.shape[1]), float(eigenvalues[0]),
                        float(np.sqrt(np.sum(negative**2))), info)


def truncated(prior: Prior, rank: int) -> LowRankPrior:
    """A dense ``prior`` (F, F) in the basis of its ``rank`` leading eigenvectors (all of them when rank >= F:
    exact up to round-off). ``captured`` = their eigenvalues' sum over the trace (negative ones, a repair's
    round-off, clipped to 0)."""
    n = len(prior.mean)
    rank = min(int(rank), n)
    eigenvalues, vectors = sla.eigh(prior.cov, subset_by_index=[n - rank, n - 1], check_finite=False)
    eigenvalues = np.maximum(eigenvalues, 0.0)
    info = {"kind": "lowrank", "basis": "eigh", "rank": rank, "captured": float(eigenvalues.sum() / prior.trace)}
    return LowRankPrior(prior.name, prior.mean, vectors, np.diag(eigenvalues), prior.min_eigenvalue, prior.correction,
                        info)
