"""Robust statistics of per-trial values: stratified bootstrap CIs, the interquartile mean, probability of improvement.

Every bootstrap draws from its own ``np.random.default_rng(BOOTSTRAP_SEED)`` (a cell's interval does not depend on
which other cells were computed); strata are the seeds (:data:`STRATUM`). Used by :func:`analysis.stats.summarise`
and :func:`analysis.stats.paired_differences` (``robust=True``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats as sps

BOOTSTRAP_SEED = 20210309
"""Seed of every bootstrap here (the paper's arXiv date): each CI draws from a fresh
``np.random.default_rng(BOOTSTRAP_SEED)``, so a cell's interval does not depend on which other cells were
computed, and reruns give the same numbers."""
BOOTSTRAP_RESAMPLES = 9999
STRATUM = "seed"
"""Bootstrap strata: trials are resampled within their seed (a sample of several seeds keeps each seed's share)."""


def bootstrap_rng() -> np.random.Generator:
    """The generator of one bootstrap CI, seeded from :data:`BOOTSTRAP_SEED`."""
    return np.random.default_rng(BOOTSTRAP_SEED)


def _pooled_mean(*samples, axis=-1):
    """Mean over all strata pooled (each stratum's sum over the total count): the statistic of a stratified
    bootstrap of the mean; vectorised over leading axes as ``scipy.stats.bootstrap`` calls it."""
    return sum(np.sum(s, axis=axis) for s in samples) / sum(s.shape[axis] for s in samples)


def _pooled_iqm(*samples, axis=-1):
    """Interquartile mean of all strata pooled (:func:`iqm` of their concatenation): the statistic of a stratified
    bootstrap of the IQM; vectorised over leading axes like :func:`_pooled_mean`."""
    return sps.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def stratified_bootstrap_ci(x: Sequence[float], strata: Sequence | None = None, level: float = 0.95,
                            rng: np.random.Generator | None = None, statistic=None,
                            n_resamples: int = BOOTSTRAP_RESAMPLES, method: str = "BCa") -> tuple[float, float]:
    """CI of ``statistic`` (default: the pooled mean) of x (n,) by a bootstrap that resamples within each stratum
    (``strata`` (n,) labels, e.g. the seeds; None: one stratum) — ``scipy.stats.bootstrap`` with one sample per
    stratum, resampled independently (``paired=False``).

    ``rng`` defaults to :func:`bootstrap_rng`. Non-finite x are dropped. Returns (lo, hi); (NaN, NaN) when n < 2;
    (v, v) when every value equals v (no spread to resample). ``statistic(*samples, axis)`` gets the strata."""
    x = np.asarray(x, dtype="float64")
    labels = np.zeros(len(x), dtype="int64") if strata is None else np.asarray(strata)
    if labels.shape != x.shape:
        raise ValueError(f"strata has shape {labels.shape}, expected one label per value {x.shape}")
    finite = np.isfinite(x)
    x, labels = x[finite], labels[finite]
    if len(x) < 2:
        return float("nan"), float("nan")
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    samples = tuple(x[labels == label] for label in pd.unique(labels))
    # BCa's jackknife needs >= 2 values per stratum; a stratum of one falls back to the percentile interval.
    method = method if min(len(s) for s in samples) >= 2 else "percentile"
    result = sps.bootstrap(samples, statistic or _pooled_mean, n_resamples=n_resamples, confidence_level=level,
                           method=method, vectorized=True, paired=False, rng=rng or bootstrap_rng())
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def iqm(x: Sequence[float]) -> float:
    """Interquartile mean: the mean of x (NaNs dropped) without its lowest and highest int(n/4) values
    (``scipy.stats.trim_mean(x, 0.25)``, as rliable's IQM). NaN for no values."""
    x = np.asarray(x, dtype="float64")
    x = x[np.isfinite(x)]
    return float(sps.trim_mean(x, 0.25)) if len(x) else float("nan")


def improvement_scores(reference: Sequence[float], rival: Sequence[float]) -> np.ndarray:
    """(n,) per paired trial: 1 where the reference is lower (better: every metric here is lower-better), 1/2 on a
    tie, 0 where it is higher. Their mean is the probability of improvement P(reference < rival)."""
    reference, rival = np.asarray(reference, dtype="float64"), np.asarray(rival, dtype="float64")
    if reference.shape != rival.shape:
        raise ValueError(f"reference {reference.shape} and rival {rival.shape}: expected one value each per pair")
    return np.where(reference < rival, 1.0, np.where(reference == rival, 0.5, 0.0))


ROBUST = ["iqm", "iqm_lo", "iqm_hi", "boot_lo", "boot_hi"]
"""Columns of :func:`_robust`: each statistic with its own stratified bootstrap CI (the IQM's, the mean's)."""


def _robust(df: pd.DataFrame, by: list[str], level: float) -> pd.DataFrame:
    """Per `by` (strata: :data:`STRATUM`): the IQM of `value` with the stratified bootstrap CI of the IQM
    (iqm_lo, iqm_hi), and the stratified bootstrap CI of the mean (boot_lo, boot_hi)."""
    rows = []
    for key, g in df.groupby(by, sort=True):
        x = g["value"].to_numpy()
        strata = g[STRATUM].to_numpy() if STRATUM in g else None
        iqm_lo, iqm_hi = stratified_bootstrap_ci(x, strata, level, statistic=_pooled_iqm)
        lo, hi = stratified_bootstrap_ci(x, strata, level)
        rows.append({**dict(zip(by, key, strict=True)), "iqm": iqm(x), "iqm_lo": iqm_lo, "iqm_hi": iqm_hi,
                     "boot_lo": lo, "boot_hi": hi})
    return pd.DataFrame(rows, columns=[*by, *ROBUST])


def probability_of_improvement(pairs: pd.DataFrame, by: list[str], level: float) -> pd.DataFrame:
    """P(reference < rival) per `by` from paired rows (value_ref, value_base): the mean of
    :func:`improvement_scores`, with its stratified bootstrap CI (p_lo, p_hi; percentile method, the scores being
    0 / ½ / 1)."""
    rows = []
    for key, g in pairs.groupby(by, sort=True):
        ok = g["value_ref"].notna() & g["value_base"].notna()
        scores = improvement_scores(g.loc[ok, "value_ref"], g.loc[ok, "value_base"])
        strata = g.loc[ok, STRATUM].to_numpy() if STRATUM in g else None
        lo, hi = stratified_bootstrap_ci(scores, strata, level, method="percentile")
        rows.append({**dict(zip(by, key, strict=True)), "p_improve": float(scores.mean()) if len(scores) else np.nan,
                     "p_lo": lo, "p_hi": hi})
    return pd.DataFrame(rows, columns=[*by, "p_improve", "p_lo", "p_hi"])
