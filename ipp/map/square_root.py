"""The square-root form of the low-rank map's K×K coefficient covariance, C = R Rᵀ with R lower triangular
(:mod:`ipp.map.lowrank`), and the BLAS kernels on it: Gram matrices by syrk on one triangle, products with R by
trmm, traces, and the row norms of Φ R (per-facet variances). Shared by the map and by the low-rank prior's
nugget (:mod:`ipp.map.lowrank_prior`), which needs diag(Φ C Φᵀ) computed exactly as the map computes it."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from scipy.linalg.blas import dsyrk, dtrmm


def gram(rows: np.ndarray, lower: bool = False) -> np.ndarray:
    """(K, K) ``rowsᵀ rows`` for ``rows`` (n, K), by BLAS syrk on one triangle, mirrored; ``lower=True``: only
    the lower triangle is valid (for LAPACK routines that read no more)."""
    rows = np.asarray(rows, dtype=np.float64)
    if rows.shape[0] == 0:
        return np.zeros((rows.shape[1], rows.shape[1]))
    if lower:
        return dsyrk(1.0, rows, trans=1, lower=1)  # Fortran order, lower triangle
    upper = dsyrk(1.0, rows, trans=1, lower=0)  # Fortran rowsᵀ rows, upper triangle
    return np.triu(upper) + np.triu(upper, 1).T


def square_root(coef: np.ndarray) -> np.ndarray:
    """Lower-triangular R (K, K) with R Rᵀ = ``coef``: its Cholesky factor when positive definite, else from an
    eigendecomposition with negative round-off clipped (a rank-deficient C, e.g. an exact-rank prior)."""
    symmetric = 0.5 * (coef + coef.T)
    if np.count_nonzero(symmetric - np.diag(np.diagonal(symmetric))) == 0:
        return np.diag(np.sqrt(np.maximum(np.diagonal(symmetric), 0.0)))  # diagonal C: its square root exactly
    try:
        return sla.cholesky(symmetric, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        eigenvalues, vectors = sla.eigh(symmetric, check_finite=False)
        return lower_triangular(vectors * np.sqrt(np.maximum(eigenvalues, 0.0)))


def lower_triangular(root: np.ndarray) -> np.ndarray:
    """Lower-triangular L (K, K) with L Lᵀ = ``root`` ``root``ᵀ: Lᵀ is the R of a QR of ``root``ᵀ (orthogonal
    factors cancel), stable where a Cholesky of the product would square the condition number."""
    return np.ascontiguousarray(sla.qr(root.T, mode="r", check_finite=False)[0].T)


def times_root(rows: np.ndarray, root: np.ndarray) -> np.ndarray:
    """``rows`` (n, K) @ ``root`` (K, K, lower triangular), C-ordered: BLAS trmm as Rᵀ rowsᵀ on the transposed
    (Fortran) view, no copy of ``rows``."""
    rows = np.ascontiguousarray(rows, dtype=np.float64)
    return dtrmm(1.0, root, rows.T, side=0, lower=1, trans_a=1).T


def trace_of(root: np.ndarray, gram: np.ndarray) -> float:
    """Tr(R Rᵀ G) = Σ (G R) ∘ R."""
    return float(np.sum((gram @ root) * root))


def gram_sandwich(root: np.ndarray, gram: np.ndarray) -> np.ndarray:
    """Rᵀ G R (K, K), exactly symmetric."""
    sandwich = root.T @ (gram @ root)
    return 0.5 * (sandwich + sandwich.T)


ROW_BLOCK = 8192  # rows of Φ per block of the variance: a (block, K) temporary instead of (F, K)


def row_norms(basis: np.ndarray, root: np.ndarray) -> np.ndarray:
    """(F,) Σ_k (Φ R)_ik², block by block."""
    out = np.empty(len(basis))
    for start in range(0, len(basis), ROW_BLOCK):
        block = times_root(basis[start:start + ROW_BLOCK], root)
        out[start:start + ROW_BLOCK] = np.einsum("ij,ij->i", block, block)
    return out
