"""The dense map backend (``map=dense``): mean and F×F covariance over facets, Kalman fusion (paper §IV-B,
Eq. 3–4).

``fuse`` is the only mutator: it updates the map in place, because the covariance is a dense F×F matrix
and a copy per measurement would double the memory traffic. Planners never call it; they work on
``copy()`` or on the covariance read-only.

Every F×F update goes through BLAS rank-k kernels (syrk / syr2k) on one triangle, mirrored after: half
the flops of general products, and the matrices stay exactly symmetric.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import scipy.linalg as sla
from scipy.linalg.blas import dsyr2k, dsyrk
from scipy.linalg.lapack import dpftrf, dpftri

# the dense limit's home is ipp.priors (a dense prior is the first F×F matrix a trial forms); re-exported here
from ipp.priors import MAX_FACETS, Prior, check_dense_size  # noqa: F401


class GaussianMap:
    """Map of a scalar field over F facets.

    Attributes:
        mean: (F,) posterior mean.
        cov: (F, F) posterior covariance, symmetric PSD.
        mapped: (F,) bool, facets the metrics count (unmapped facets are still estimated, via correlation).
    """

    def __init__(self, mean: np.ndarray, cov: np.ndarray, mapped: np.ndarray | None = None):
        """Own C-contiguous float64 copies of ``mean`` (F,) and ``cov`` (F, F), whatever their layout or dtype.

        Fusion rewrites ``cov`` in place through BLAS (:func:`_gram`, :func:`_subtract_symmetric_product`),
        which needs exactly this layout; a Fortran-ordered or strided view (``K.T``, a LAPACK output, a slice
        of a bigger array), float32 or integer input is copied into it here, so it gives the same map as a
        C-ordered float64 copy. ``cov`` must be finite and symmetric (BLAS reads one triangle).
        """
        self.mean = _real_array("mean", mean, ndim=1)
        n = len(self.mean)
        self.cov = _real_array("cov", cov, ndim=2)
        if self.cov.shape != (n, n):
            raise ValueError(f"GaussianMap: cov has shape {self.cov.shape}, expected ({n}, {n}) for {n} facets")
        _check_symmetric(self.cov)
        self.mapped = np.ones(n, dtype=bool) if mapped is None else np.array(mapped, dtype=bool).ravel()
        if self.mapped.shape != (n,):
            raise ValueError(f"GaussianMap: mapped has {self.mapped.size} entries, expected one per facet ({n})")
        self._cov_squared: np.ndarray | None = None  # P W P, formed on first use, then kept current by fusion

    @classmethod
    def from_prior(cls, prior: Prior, mapped: np.ndarray | None = None) -> GaussianMap:
        return cls(prior.mean, prior.cov, mapped)

    def copy(self) -> GaussianMap:
        """An independent twin (no re-validation: this map's arrays are already checked and C float64)."""
        twin = object.__new__(GaussianMap)
        twin.mean, twin.cov, twin.mapped = self.mean.copy(), self.cov.copy(), self.mapped.copy()
        twin._cov_squared = None if self._cov_squared is None else self._cov_squared.copy()
        return twin

    @property
    def cov_squared(self) -> np.ndarray:
        """(F, F) ``P W P``, W the diagonal mask of mapped facets: what the information gain reads (Eq. 5).

        Formed on first use (one F²·F_m syrk); from then on each fusion of m facets corrects it by a
        rank-2m update, O(F² m), instead of the F³ of forming it again at every replan. Read only.
        """
        if self._cov_squared is None:
            squared = np.empty_like(self.cov, order="C")
            _gram(self.cov[:, self.mapped], out=squared)
            self._cov_squared = squared
        return self._cov_squared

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
        self._downdate(facets, whitened, factor[0])

    def fuse_covariance(self, facets, noise_var) -> None:
        """Covariance-only update (Eq. 4): what planning uses, since P⁺ does not depend on the values."""
        facets, _, noise_var = self._check(facets, np.zeros(len(np.atleast_1d(facets))), noise_var)
        if len(facets):
            whitened, factor = self._gain_factor(facets, noise_var)
            self._downdate(facets, whitened, factor[0])

    def _downdate(self, facets: np.ndarray, whitened: np.ndarray, factor: np.ndarray) -> None:
        """``P⁺ = P − WᵀW`` (Eq. 4), and ``Q = P W P`` with it if formed.

        With ``B = L⁻¹ H Q`` (= W M P, M the mapped mask) and ``C = L⁻¹ H Q Hᵀ L⁻ᵀ`` (= W M Wᵀ),
        ``P⁺ M P⁺ = Q − WᵀE − EᵀW`` for ``E = B − C W / 2``: one syr2k, no F×F×F product.
        """
        if self._cov_squared is not None:
            squared = self._cov_squared
            rows = sla.solve_triangular(factor, squared[facets], lower=True, check_finite=False)  # B (m, F)
            inner = sla.solve_triangular(factor, rows[:, facets].T, lower=True, check_finite=False)  # C (m, m)
            correction = rows - 0.5 * (inner @ whitened)  # E (m, F)
            _subtract_symmetric_product(squared, whitened, correction)
            _mirror_upper(squared)
        _require_in_place_target(self.cov, "GaussianMap.cov")
        written = dsyrk(-1.0, whitened.T, beta=1.0, c=self.cov.T, trans=0, lower=1, overwrite_c=1)
        _check_wrote_in_place(written, self.cov, "dsyrk")
        _mirror_upper(self.cov)

    def _check(self, facets, values, noise_var):
        return check_readings(len(self.mean), facets, values, noise_var)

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

    # -- the backend interface of ipp.map (beyond the attributes and methods above) --------------------

    def trace_all(self) -> float:
        """Tr(P) over every facet, the unmapped ones too (``metrics.trace=all``, the authors')."""
        return float(np.trace(self.cov))

    def information_gain(self) -> InformationGain:
        """The fast information gain (Eq. 5) on this map as it is now (see :class:`InformationGain`)."""
        return InformationGain(self)

    def health(self) -> dict:
        """:func:`covariance_health` of the covariance: what a trial records about its final map."""
        return covariance_health(self.cov)

    def fingerprint(self) -> tuple:
        """:func:`fingerprint` of the mean and the covariance (ipp.guard: a planner must not change them)."""
        return fingerprint(self.mean, self.cov)


PSD_TOLERANCE = 1e-9  # the final covariance's min eigenvalue must stay >= -PSD_TOLERANCE × trace


def fingerprint(*arrays: np.ndarray) -> tuple:
    """(shape, dtype, digest) of each array, for ipp.guard's check that a planner left a map unchanged.

    Digest: the CRC-32 of the bytes of a 1-D array; of a 2-D array (F × F, the expensive one) the CRC-32 of the sums
    of its bit patterns (as uint64, wrapping) along each axis, F + F numbers. Integer sums are exact and order-free,
    so an unchanged array always gives the same digest; a change of any one entry, or of several that do not cancel
    in every row and column sum mod 2^64, changes it. ~3× cheaper than a CRC-32 of the F² bytes."""
    def digest(a: np.ndarray) -> int:
        a = np.ascontiguousarray(a)
        if a.ndim != 2 or a.dtype.itemsize != 8:
            return zlib.crc32(a)
        bits = a.view(np.uint64)
        return zlib.crc32(np.concatenate([bits.sum(axis=0), bits.sum(axis=1)]))

    return tuple((a.shape, a.dtype.str, digest(a)) for a in arrays)


def covariance_health(cov: np.ndarray) -> dict:
    """Symmetry error of the final covariance and whether it is symmetric PSD within ``PSD_TOLERANCE × trace``
    (``covariance_ok``; a trial whose map is not is flagged, not hidden).

    PSD is decided by a Cholesky factorisation of ``P + bound·I`` (it succeeds iff every eigenvalue exceeds
    −bound; a sixth of the cost of all eigenvalues). Only a failing map pays for ``final_min_eigenvalue``, the
    diagnostic; a healthy one records None there.
    """
    symmetry = float(np.abs(cov - cov.T).max())
    trace = float(np.trace(cov))
    bound = PSD_TOLERANCE * max(abs(trace), np.finfo(float).tiny)
    finite = bool(np.isfinite(cov).all())
    shifted = cov.copy()  # one F×F temporary, factorised in place
    shifted.flat[:: len(cov) + 1] += bound
    try:
        sla.cholesky(shifted, lower=True, overwrite_a=True, check_finite=False)
        positive = finite
    except np.linalg.LinAlgError:
        positive = False
    smallest = None if positive else (float(np.linalg.eigvalsh(cov)[0]) if finite else math.nan)
    return {"final_symmetry_error": symmetry, "final_min_eigenvalue": smallest, "final_trace": trace,
            "covariance_ok": bool(symmetry <= bound and positive)}


def check_readings(n_facets: int, facets, values, noise_var) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``facets`` (m,) int64 in 0..F−1, ``values`` (m,) finite, ``noise_var`` (m,) positive and finite, as
    float64 arrays, or a one-line ValueError: what every map backend's fusion is handed."""
    facets = np.asarray(facets, dtype=np.int64).ravel()
    values = np.asarray(values, dtype=np.float64).ravel()
    noise_var = np.broadcast_to(np.asarray(noise_var, dtype=np.float64), facets.shape)
    if values.shape != facets.shape:
        raise ValueError(f"fuse: {len(values)} values for {len(facets)} facets, expected one per facet")
    outside = facets[(facets < 0) | (facets >= n_facets)]
    if len(outside):
        raise ValueError(f"fuse: facet index {outside[0]} out of range, expected 0..{n_facets - 1}")
    if not (np.all(noise_var > 0) and np.all(np.isfinite(noise_var))):
        raise ValueError("fuse: noise variances must be positive and finite")
    if not np.all(np.isfinite(values)):
        raise ValueError("fuse: measured values must be finite")
    return facets, values, noise_var


def _real_array(name: str, value, ndim: int) -> np.ndarray:
    """A C-contiguous float64 copy of the finite real ``value`` with ``ndim`` dimensions, or a one-line
    ValueError. Finiteness is read from max and min (NaN and inf propagate), so no F×F temporary is made."""
    array = np.asarray(value)
    if array.dtype.kind not in "iuf":
        raise ValueError(f"GaussianMap: {name} has dtype {array.dtype}, expected real numbers (float or int)")
    if array.ndim != ndim:
        raise ValueError(f"GaussianMap: {name} has shape {array.shape}, expected {ndim} dimension(s)")
    array = np.array(array, dtype=np.float64, order="C")  # always a copy: the map owns and mutates it
    if array.size and not (np.isfinite(array.max()) and np.isfinite(array.min())):
        raise ValueError(f"GaussianMap: {name} has NaN/inf entries, expected finite numbers")
    return array


SYMMETRY_TOLERANCE = 1e-10
"""Largest ``|P − Pᵀ|`` accepted, relative to ``max |P|``: BLAS reads only one triangle of P, so a matrix
further from symmetric would silently become another one."""


def _check_symmetric(matrix: np.ndarray) -> None:
    """Raise unless the finite square ``matrix`` is symmetric within :data:`SYMMETRY_TOLERANCE`, comparing
    tile (i, j) with tile (j, i)ᵀ over the upper triangle of tiles: both fit in cache, and the temporaries
    stay small at 20k facets (≈ 0.3 s at 8k facets, like one copy of the matrix)."""
    if matrix.size == 0:
        return
    scale = max(float(matrix.max()), -float(matrix.min()))
    worst, n, step = 0.0, len(matrix), _MIRROR_BLOCK
    for i in range(0, n, step):
        for j in range(i, n, step):
            worst = max(worst, float(np.abs(matrix[i:i + step, j:j + step] - matrix[j:j + step, i:i + step].T).max()))
    if worst > SYMMETRY_TOLERANCE * scale:
        raise ValueError(f"GaussianMap: cov is not symmetric (max |P - P^T| = {worst:.3g}, max |P| = {scale:.3g}), "
                         "expected a symmetric covariance")


def _require_in_place_target(matrix: np.ndarray, name: str) -> None:
    """Raise unless ``matrix`` is what BLAS rank-k updates with ``overwrite_c`` write into directly: a square,
    writeable, C-contiguous float64 array (its transpose is then the Fortran array BLAS expects). Any other
    layout makes scipy's wrapper work on a copy, and the update would be lost."""
    if not (isinstance(matrix, np.ndarray) and matrix.dtype == np.float64 and matrix.ndim == 2
            and matrix.shape[0] == matrix.shape[1] and matrix.flags.c_contiguous and matrix.flags.writeable):
        layout = (f"dtype {matrix.dtype}, shape {matrix.shape}, C-contiguous {matrix.flags.c_contiguous}, "
                  f"writeable {matrix.flags.writeable}") if isinstance(matrix, np.ndarray) else type(matrix).__name__
        raise ValueError(f"{name}: {layout}; expected a square, writeable, C-contiguous float64 matrix "
                         "(BLAS would update a copy)")


def _check_wrote_in_place(written: np.ndarray, matrix: np.ndarray, routine: str) -> None:
    """Raise if the BLAS ``routine`` returned its result somewhere other than ``matrix``'s own memory."""
    if written.ctypes.data != matrix.ctypes.data or written.shape != matrix.T.shape:
        raise RuntimeError(f"{routine} wrote its result to a copy, not in place: the update would be lost")


def _gram(columns: np.ndarray, out: np.ndarray) -> None:
    """Write ``A Aᵀ`` (F, F) for ``A = columns`` (F, m) into the C-contiguous ``out`` by BLAS syrk (beta = 0:
    ``out``'s prior contents are never read, so it may come from ``np.empty``)."""
    _require_in_place_target(out, "_gram: out")
    written = dsyrk(1.0, columns.T, beta=0.0, c=out.T, trans=1, lower=1, overwrite_c=1)  # out's upper triangle
    _check_wrote_in_place(written, out, "dsyrk")
    _mirror_upper(out)


SYR2K_ROWS = 256
"""Rows per dsyr2k call: OpenBLAS 0.3.31 (numpy/scipy's wheels) segfaults in dsyr2k for ~800 rows on a
≥ 12k-facet matrix (seen on this machine); a sum over row blocks is the same update."""


def _subtract_symmetric_product(matrix: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
    """``matrix −= aᵀb + bᵀa`` on the upper triangle of the C-contiguous symmetric ``matrix`` (F, F), in place,
    for ``a``, ``b`` (m, F): BLAS syr2k over blocks of :data:`SYR2K_ROWS` rows (a C-order symmetric matrix is
    its own Fortran-order transpose, so BLAS writes into it directly)."""
    _require_in_place_target(matrix, "_subtract_symmetric_product: matrix")
    for start in range(0, len(a), SYR2K_ROWS):
        rows = slice(start, start + SYR2K_ROWS)
        written = dsyr2k(-1.0, a[rows].T, b[rows].T, beta=1.0, c=matrix.T, trans=0, lower=1, overwrite_c=1)
        _check_wrote_in_place(written, matrix, "dsyr2k")


_MIRROR_BLOCK = 256  # rows per block: two blocks of a 20k-facet matrix fit in cache


def _mirror_upper(matrix: np.ndarray) -> None:
    """Copy the upper triangle of the square C-contiguous ``matrix`` onto its lower one, in place, block by
    block (a whole-matrix transposed copy would stride through memory)."""
    n = len(matrix)
    for start in range(0, n, _MIRROR_BLOCK):
        stop = min(start + _MIRROR_BLOCK, n)
        diagonal = matrix[start:stop, start:stop]
        lower = np.tril_indices(stop - start, -1)
        diagonal[lower] = diagonal.T[lower]
        matrix[stop:, start:stop] = matrix[start:stop, stop:].T


def merge_repeats(facets, noise_var) -> tuple[np.ndarray, np.ndarray]:
    """Merge repeated facets of a batch of measurements: precisions add.

    Exact for the covariance update (Eq. 4): k readings of one facet with variances r_i inform it like one
    reading of variance 1 / Σ 1/r_i. Returns ``(unique facets (u,), merged variances (u,))``.
    """
    unique, inverse = np.unique(np.asarray(facets, dtype=np.int64), return_inverse=True)
    precision = np.bincount(inverse, weights=1.0 / np.asarray(noise_var, dtype=np.float64), minlength=len(unique))
    return unique, 1.0 / precision


def rfp_layout(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Which element of a symmetric n×n matrix A each entry of its rectangular full packed (RFP) form holds,
    in LAPACK's layout for ``TRANSR='N', UPLO='L'`` (``dtrttf``; Gustavson et al., LAWN 199).

    RFP stores the lower triangle in n(n+1)/2 numbers as a column-major array on which ``dpftrf`` /
    ``dpftri`` run blocked BLAS-3 code. With k = n/2 (n even) it is (n+1)×k: entry (r, j) holds A[r−1, j]
    for r > j, else A[k+j, k+r]; with k = (n+1)/2 (n odd) it is n×k: A[r, j] for r ≥ j, else A[k+j−1, k+r].
    Returns ``(rows, cols)``, each (n(n+1)/2,) in the array's storage order, with rows ≥ cols.
    """
    k, depth = (n // 2, n + 1) if n % 2 == 0 else ((n + 1) // 2, n)
    r, j = np.arange(depth), np.arange(k)[:, None]  # (k, depth) in C order = the array's column-major order
    shift = 1 if n % 2 == 0 else 0
    lower = r >= j + shift
    rows = np.where(lower, r - shift, k + j - 1 + shift)
    cols = np.where(lower, j, k + np.minimum(r, n - k - 1))  # the clip only touches entries `lower` keeps
    return rows.ravel(), cols.ravel()


def rfp_diagonal(n: int) -> np.ndarray:
    """Positions (n,) of A[0, 0], …, A[n−1, n−1] in the RFP form of :func:`rfp_layout`."""
    i = np.arange(n)
    if n % 2 == 0:
        k = n // 2
        return np.where(i < k, i * (n + 2) + 1, (i - k) * (n + 2))
    k = (n + 1) // 2
    return np.where(i < k, i * (n + 1), (i - k) * (n + 1) + n)


class InformationGain:
    """Fast information gain ``I = Tr(P⁻) − Tr(P⁺)`` over mapped facets (paper Eq. 5) on a fixed map.

    For a batch of readings of facets V (repeats merged) with noise R = diag(r_V), the covariance update is
    order-free, and ``Tr_m(P⁻) − Tr_m(P⁺) = Tr(S⁻¹ (P W P)_VV)`` with ``S = P_VV + R`` and ``W`` the
    diagonal mask of mapped facets. ``P W P`` (F, F) is the map's own :attr:`GaussianMap.cov_squared`, kept
    current by fusion; each candidate then costs one |V|×|V| Cholesky and inverse instead of a full
    O(F²·|V|) update per reading.

    Both V×V blocks are gathered straight into LAPACK's rectangular full packed form (:func:`rfp_layout`):
    half the scattered reads of the full blocks, and ``dpftrf`` + ``dpftri`` are faster than ``dpotrf`` +
    ``dpotri`` at these sizes (≈ 290 vs 390 µs at |V| = 170, one thread).
    """

    def __init__(self, gmap: GaussianMap):
        self.cov = gmap.cov  # read only
        self.cov_squared = gmap.cov_squared  # read only
        # Gather buffers reused across candidates: a fresh result per call costs more than the gather itself
        # (page faults on new memory), and a CMA-ES replan scores hundreds of candidates.
        self._work = (np.empty(0), np.empty(0))

    def _packed_blocks(self, facets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P_VV and Q_VV in RFP form, each (|V|(|V|+1)/2,), for sorted unique ``facets``, in the reused
        buffers (valid until the next call)."""
        n, size = len(self.cov), len(facets)
        if facets[0] < 0 or facets[-1] >= n:
            raise IndexError(f"information gain: facet index {facets[0] if facets[0] < 0 else facets[-1]} "
                             f"out of range, expected 0..{n - 1}")
        rows, cols = rfp_layout(size)
        flat = facets[rows] * n + facets[cols]  # one index for both gathers
        packed = len(flat)
        if len(self._work[0]) < packed:
            self._work = (np.empty(packed), np.empty(packed))
        # mode="clip" skips numpy's per-element bounds error path; the range is checked above.
        return tuple(matrix.take(flat, out=work[:packed], mode="clip")
                     for matrix, work in zip((self.cov, self.cov_squared), self._work, strict=True))

    def __call__(self, facets, noise_var) -> float:
        """Gain of fusing readings of ``facets`` (m,) with variances ``noise_var`` (m,); 0 for none.

        Raises ``numpy.linalg.LinAlgError`` if S is not positive definite (a broken covariance)."""
        facets, noise_var = merge_repeats(facets, noise_var)
        size = len(facets)
        if size == 0:
            return 0.0
        innovation, squared = self._packed_blocks(facets)
        diagonal = rfp_diagonal(size)
        innovation[diagonal] += noise_var
        factor, info = dpftrf(size, innovation, transr="N", uplo="L", overwrite_a=1)
        if info == 0:
            inverse, info = dpftri(size, factor, transr="N", uplo="L", overwrite_a=1)  # S⁻¹, packed in place
        if info != 0:
            raise np.linalg.LinAlgError(f"information gain: S = P_VV + R is not positive definite (LAPACK info {info})")
        # Tr(S⁻¹ Q_VV) = Σ_ij S⁻¹_ij Q_ij = 2 Σ_{i≥j} S⁻¹_ij Q_ij − Σ_i S⁻¹_ii Q_ii (both symmetric)
        return float(2.0 * np.dot(inverse, squared) - np.dot(inverse[diagonal], squared[diagonal]))
