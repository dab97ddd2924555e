"""The piecewise-polynomial algebra behind :class:`ipp.trajectory.Trajectory` (paper §IV-D.1; Richter, Bry &
Roy 2016): every segment on normalised time τ = t / T ∈ [0, 1], its cost ``A⁻ᵀ Q A⁻¹`` one constant matrix per
(k, r) computed in exact rational arithmetic, the unconstrained QP for the free knot derivatives
(``d_P* = −R_PP⁻¹ R_PF d_F``, Jacobi-scaled), monomial coefficients on the centred time u = 2τ − 1 ∈ [−1, 1],
derivative bases, and the peak |dq/du| of a segment (grid plus Newton). No trajectory state lives here: the
trajectory module allocates times, validates, stretches and samples.

Shapes: S segments, N = S + 1 knots, k coefficients per segment, m = k / 2 continuous derivatives, D dimensions.
"""

from __future__ import annotations

import math
from fractions import Fraction
from functools import cache, lru_cache
from typing import NamedTuple

import numpy as np


def _falling(i: int, j: int) -> int:
    """i! / (i − j)!, the factor of the j-th derivative of τ^i (0 when j > i)."""
    return math.perm(i, j) if j <= i else 0


def _exact_inverse(matrix: list[list[Fraction]]) -> list[list[Fraction]]:
    n = len(matrix)
    aug = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(matrix)]
    for col in range(n):
        pivot = next(r for r in range(col, n) if aug[r][col] != 0)
        aug[col], aug[pivot] = aug[pivot], aug[col]
        p = aug[col][col]
        aug[col] = [x / p for x in aug[col]]
        for r in range(n):
            if r != col and aug[r][col] != 0:
                f = aug[r][col]
                aug[r] = [x - f * y for x, y in zip(aug[r], aug[col], strict=True)]
    return [row[n:] for row in aug]


@cache
def _exact_a_inverse(coefficients: int) -> tuple[tuple[Fraction, ...], ...]:
    k, m = coefficients, coefficients // 2
    a = [[Fraction(_falling(i, j) if i == j else 0) for i in range(k)] for j in range(m)]
    a += [[Fraction(_falling(i, j)) for i in range(k)] for j in range(m)]
    return tuple(tuple(row) for row in _exact_inverse(a))


def _frozen(rows: object) -> np.ndarray:
    out = np.array([[float(x) for x in row] for row in rows])  # type: ignore[union-attr]
    out.setflags(write=False)
    return out


@cache
def _a_inverse_centred(coefficients: int) -> np.ndarray:
    """``A_u⁻¹`` (k, k) on u = 2τ − 1 ∈ [−1, 1]: end derivatives [q⁽⁰…m−1⁾(−1), q⁽⁰…m−1⁾(1)] → monomial
    coefficients in u. Used for evaluation only: its entries are O(1–10) where the τ-basis inverse reaches
    ~3e3 (k = 12) to ~1e7 (k = 20), so positions and knot derivatives come back to ~1e-12."""
    k, m = coefficients, coefficients // 2
    a = [[Fraction(_falling(i, j) * (-1) ** (i - j)) if i >= j else Fraction(0) for i in range(k)] for j in range(m)]
    a += [[Fraction(_falling(i, j)) for i in range(k)] for j in range(m)]
    return _frozen(_exact_inverse(a))


@cache
def cost_matrix(coefficients: int, derivative: int) -> np.ndarray:
    """``H = A⁻ᵀ Q A⁻¹`` (k, k) on τ ∈ [0, 1]: ∫₀¹ (q⁽ʳ⁾)² dτ = dᵀ H d in end-derivative coordinates
    (Richter et al. 2016, Eq. 5–7), computed exactly in rationals and rounded once."""
    k, r = coefficients, derivative
    a_inv = _exact_a_inverse(k)
    q = [
        [
            Fraction(_falling(i, r) * _falling(j, r), i + j - 2 * r + 1) if i >= r and j >= r else Fraction(0)
            for j in range(k)
        ]
        for i in range(k)
    ]
    qa = [[sum(q[p][s] * a_inv[s][j] for s in range(r, k)) for j in range(k)] for p in range(k)]
    h = [[sum(a_inv[p][i] * qa[p][j] for p in range(r, k)) for j in range(k)] for i in range(k)]
    return _frozen(h)


class Layout(NamedTuple):
    """Index bookkeeping for the assembled problem; variables are ordered free first, then fixed."""

    n_free: int
    flat: np.ndarray  # (S·2m·2m,) flat index into the (Nm, Nm) reordered R of each segment entry
    exponent: np.ndarray  # (2m, 2m) T-exponent 1 − 2r + i + j of each segment entry
    knot_slot: np.ndarray  # (N, m) reordered variable index of knot n, derivative j
    position_slot: np.ndarray  # (N,) index into the fixed block of each knot's position
    orders: np.ndarray  # (2m,) derivative order of each segment end entry


@lru_cache(maxsize=64)
def layout(coefficients: int, derivative: int, n_segments: int, end_free_from: int | None = None) -> Layout:
    """Which knot derivatives are free: orders 1…m−1 at interior knots, and at the two ends the orders from
    ``end_free_from`` up (None: none, every end derivative 1…m−1 is fixed to 0)."""
    m, n = coefficients // 2, n_segments + 1
    is_free = np.zeros((n, m), dtype=bool)
    is_free[1:-1, 1:] = True
    if end_free_from is not None:
        is_free[[0, -1], max(end_free_from, 1):] = True
    order = np.concatenate([np.flatnonzero(is_free.ravel()), np.flatnonzero(~is_free.ravel())])
    knot_slot = np.empty(n * m, dtype=np.intp)
    knot_slot[order] = np.arange(n * m)
    knot_slot = knot_slot.reshape(n, m)
    n_free = int(is_free.sum())
    orders = np.concatenate([np.arange(m), np.arange(m)])
    exponent = 1 - 2 * derivative + orders[:, None] + orders[None, :]
    seg_vars = np.concatenate([knot_slot[:-1], knot_slot[1:]], axis=1)  # (S, 2m)
    flat = (seg_vars[:, :, None] * (n * m) + seg_vars[:, None, :]).ravel()
    position_slot = knot_slot[:, 0] - n_free
    for arr in (flat, exponent, knot_slot, position_slot, orders):
        arr.setflags(write=False)
    return Layout(n_free, flat, exponent, knot_slot, position_slot, orders)


def solve_knot_derivatives(values: np.ndarray, times: np.ndarray, coefficients: int, derivative: int,
                           end_free_from: int | None = None) -> np.ndarray:
    """Knot derivatives (N, m, D) minimising Σ_s ∫ ‖p⁽ʳ⁾‖² through ``values`` (N, D), at rest at both
    ends, for segment durations ``times`` (S,) — the unconstrained QP of Richter et al.
    (2016): ``d_P* = −R_PP⁻¹ R_PF d_F``. ``end_free_from``: the end derivatives of that order and above are
    free too (:func:`layout`; None: all fixed to 0)."""
    m = coefficients // 2
    n_knots, dims = values.shape
    lay = layout(coefficients, derivative, len(times), end_free_from)
    h = cost_matrix(coefficients, derivative)
    blocks = h * times[:, None, None] ** lay.exponent  # (S, 2m, 2m)
    nm = n_knots * m
    r = np.bincount(lay.flat, weights=blocks.ravel(), minlength=nm * nm).reshape(nm, nm)
    fixed = np.zeros((nm - lay.n_free, dims))
    fixed[lay.position_slot] = values
    nf = lay.n_free
    if nf:
        r_pp = r[:nf, :nf]
        scale = 1.0 / np.sqrt(np.diag(r_pp))
        rhs = -(r[:nf, nf:] @ fixed) * scale[:, None]
        free = np.linalg.solve(r_pp * scale[:, None] * scale[None, :], rhs) * scale[:, None]
        stacked = np.concatenate([free, fixed])
    else:
        stacked = fixed
    return stacked[lay.knot_slot]


def segment_coefficients(knot_derivatives: np.ndarray, times: np.ndarray, coefficients: int) -> np.ndarray:
    """Monomial coefficients (S, k, D) on u = 2(t − tₛ)/Tₛ − 1 ∈ [−1, 1] from knot derivatives (N, m, D)
    in t-units."""
    m = coefficients // 2
    a_inv = _a_inverse_centred(coefficients)
    u_scale = (0.5 * times[:, None]) ** np.arange(m)  # d^j/du^j = (T/2)^j d^j/dt^j
    ends = np.concatenate(
        [knot_derivatives[:-1] * u_scale[:, :, None], knot_derivatives[1:] * u_scale[:, :, None]], axis=1
    )
    return np.matmul(a_inv, ends)  # (k, k) @ (S, k, D); matmul, not einsum: ~10× less overhead


@lru_cache(maxsize=64)
def derivative_factors(coefficients: int, order: int) -> np.ndarray:
    """(k,) factors i!/(i−order)! for evaluating the order-th derivative of a monomial series."""
    out = np.array([_falling(i, order) for i in range(coefficients)], dtype=float)
    out.setflags(write=False)
    return out


def derivative_basis(u: np.ndarray, coefficients: int, order: int, powers: np.ndarray | None = None) -> np.ndarray:
    """(T, k) row i = d^order/du^order of u^i at ``u`` (T,); ``powers`` = vander(u, k, increasing) if at hand.

    Built from products (``np.vander``), not ``u ** i``, which is ~10× slower on arrays."""
    powers = np.vander(u, coefficients, increasing=True) if powers is None else powers
    if order == 0:
        return powers
    out = np.zeros_like(powers)
    out[:, order:] = powers[:, : coefficients - order] * derivative_factors(coefficients, order)[order:]
    return out


@lru_cache(maxsize=16)
def rate_grid(coefficients: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Grid u (G,) on [−1, 1], the matrices (G, k) mapping coefficients to dq/du and d²q/du², and h²/8."""
    u = np.linspace(-1.0, 1.0, 8 * coefficients)
    v1 = derivative_basis(u, coefficients, 1)
    v2 = derivative_basis(u, coefficients, 2)
    for arr in (u, v1, v2):
        arr.setflags(write=False)
    return u, v1, v2, float((u[1] - u[0]) ** 2 / 8.0)


def peak_rates(coef: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Peak of |dq/du| over u ∈ [−1, 1] for each row of monomial coefficients ``coef`` (S, k).

    On a grid of 8k points the true peak exceeds the grid maximum by at most (h²/8)·max|q‴| ≤
    (h²/8)·Σ|c‴ᵢ| (|u| ≤ 1; an interior peak has q″ = 0, endpoint peaks are grid points). Where that
    bound is ≤ ``threshold`` (S,) it is returned as is; elsewhere the peak is refined by Newton on q″ = 0
    from every grid local maximum of |q′|, endpoints included (kept inside its neighbouring cells), and the
    largest evaluated |q′| is returned, so a value > ``threshold`` is always an attained rate.
    """
    k = coef.shape[1]
    u, v1, _, h2_8 = rate_grid(k)
    rate = np.abs(v1 @ coef.T)  # (G, S)
    peak = rate.max(axis=0)
    bound = peak + h2_8 * np.abs(coef[:, 3:] * derivative_factors(k, 3)[3:]).sum(axis=1)
    safe = bound <= threshold
    if np.all(safe):
        return bound
    padded = np.pad(rate, ((1, 1), (0, 0)), constant_values=-1.0)  # endpoints too: a peak may sit next to one
    local = (padded[1:-1] >= padded[:-2]) & (padded[1:-1] >= padded[2:])
    local[:, safe] = False
    g, s = np.nonzero(local)
    if g.size:
        last = len(u) - 1
        lo, hi, x = u[np.maximum(g - 1, 0)], u[np.minimum(g + 1, last)], u[g].copy()
        c = coef[s]
        c1 = c[:, 1:] * derivative_factors(k, 1)[1:]
        c2 = c[:, 2:] * derivative_factors(k, 2)[2:]
        c3 = c[:, 3:] * derivative_factors(k, 3)[3:]
        for _ in range(5):
            powers = np.vander(x, k - 2, increasing=True)
            d2 = (c2 * powers).sum(axis=1)
            d3 = (c3 * powers[:, : k - 3]).sum(axis=1)
            step = np.divide(d2, d3, out=np.zeros_like(d2), where=d3 != 0)
            x = np.clip(x - step, lo, hi)
        refined = np.abs((c1 * np.vander(x, k - 1, increasing=True)).sum(axis=1))
        np.maximum.at(peak, s, refined)
    return np.where(safe, bound, peak)
