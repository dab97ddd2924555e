"""Tolerances of every decision that a last-bit float difference could flip (issue 24, item 1): one home.

numpy's SIMD dispatch (AVX-512, AVX2 or the baseline: ``NPY_DISABLE_CPU_FEATURES``) and the BLAS kernel
(``OPENBLAS_CORETYPE``) change the order of sums and the last bits of transcendental functions, so the same
code computes values a few ulps apart on different machines. On the symmetric tank many candidates are
MATHEMATICALLY tied (congruent facet sets of equal area, ring poses at equal distances, facets exactly on a
range or field-of-view boundary), and an exact comparison then breaks the tie by round-off. Every selection
and threshold test that decides a plan goes through the helpers here instead:

- selections (:func:`argbest`, :func:`argleast`): the candidates within a stated tolerance of the best are tied,
  and the tie goes to the lowest index;
- thresholds (:func:`at_least`, :func:`at_most`): a value within a stated tolerance of its threshold counts as
  on it (inclusive).

The tolerances are far above round-off (~1e-15 relative per operation, ~1e-13 after the thousands of terms of
a coverage gain) and far below any real difference the planners act on (gains and areas differ by ≥ 1e-6
relative between non-congruent views; lengths of interest are ≥ 1e-3 m). A decision can still flip if a value
lies within round-off of ``best − tolerance`` or ``threshold − tolerance``, which is a measure-zero event
rather than what every symmetric tie is.
"""

from __future__ import annotations

import math

import numpy as np

SCORE_RTOL = 1e-9
"""Relative tolerance of scores compared for a selection (information gains, gain per second, covered areas,
path lengths): scores within ``SCORE_RTOL · max(|best|, SCORE_FLOOR)`` of the best are tied."""
SCORE_FLOOR = 1e-300
"""Smallest scale of a score tolerance (scores near 0 still tie only when equal to round-off)."""
LENGTH_ATOL = 1e-9
"""m: absolute tolerance of length thresholds (clearance >= radius, distance <= max_range, the camera's range,
the field of view's and incidence's projected lengths, which are ≤ 10 m here, so round-off is ~1e-14 m)."""
ANGLE_ATOL = 1e-9
"""rad: absolute tolerance of angle comparisons (azimuths of the coverage spiral, yaw wraps)."""


def _tolerance(best: float, rtol: float) -> float:
    return rtol * max(abs(best), SCORE_FLOOR)


def argbest(scores, rtol: float = SCORE_RTOL) -> int:
    """Index of the largest of ``scores`` (K,), K ≥ 1, up to ``rtol`` relative: the LOWEST index among the scores
    within ``rtol · |max|`` of the max (NaN never wins; all NaN raises)."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.ndim != 1 or len(scores) == 0 or np.isnan(scores).all():
        raise ValueError(f"argbest: scores of shape {scores.shape}, expected a non-empty (K,) array with a number")
    best = np.nanmax(scores)
    return int(np.flatnonzero(scores >= best - _tolerance(best, rtol))[0])


def argleast(scores, rtol: float = SCORE_RTOL) -> int:
    """Index of the smallest of ``scores`` (K,) up to ``rtol`` relative, ties to the lowest index (:func:`argbest`
    of the negated scores)."""
    return argbest(-np.asarray(scores, dtype=np.float64), rtol)


def beats(score: float, incumbent: float, rtol: float = SCORE_RTOL) -> bool:
    """Whether ``score`` is larger than ``incumbent`` by more than ``rtol`` relative: a candidate replaces the
    best so far (or the greedy plan) only by a real margin, never by round-off (ties keep the incumbent)."""
    margin = _tolerance(incumbent, rtol) if math.isfinite(incumbent) else 0.0  # −inf: any finite score beats it
    return bool(score > incumbent + margin)


def at_least(values, threshold, atol: float = LENGTH_ATOL):
    """``values >= threshold`` with values within ``atol`` below the threshold counted as on it (elementwise)."""
    return np.asarray(values) >= np.asarray(threshold) - atol


def at_most(values, threshold, atol: float = LENGTH_ATOL):
    """``values <= threshold`` with values within ``atol`` above the threshold counted as on it (elementwise)."""
    return np.asarray(values) <= np.asarray(threshold) + atol


def sort_key(values, atol: float = LENGTH_ATOL) -> np.ndarray:
    """``values`` rounded to multiples of ``atol``: a stable sort on this key keeps values a few ulps apart in
    index order (unless they straddle a rounding boundary, a measure-zero event)."""
    return np.round(np.asarray(values, dtype=np.float64) / atol)
