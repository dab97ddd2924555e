"""Robust statistics of analysis.stats against hand computations on small arrays: the interquartile mean, the
probability of improvement, and the stratified bootstrap (checked against an independent naive resampler and
against exact enumeration of every resample)."""

from __future__ import annotations

import itertools

import numpy as np
import pandas as pd
import pytest

from analysis import robust, stats


def test_iqm_is_the_mean_of_the_middle_half():
    # n = 8: sorted 1 2 3 4 5 6 7 100, int(8/4) = 2 cut from each end → mean(3, 4, 5, 6)
    assert stats.iqm([7, 1, 100, 3, 5, 2, 6, 4]) == pytest.approx(4.5, abs=1e-15)
    # n = 5: int(5/4) = 1 cut from each end → mean(2, 3, 4)
    assert stats.iqm([5, 1, 3, 2, 4]) == pytest.approx(3.0, abs=1e-15)
    # n = 3: nothing cut (int(0.75) = 0) → the plain mean; NaNs dropped first
    assert stats.iqm([1.0, np.nan, 2.0, 6.0]) == pytest.approx(3.0, abs=1e-15)
    assert np.isnan(stats.iqm([]))


def test_probability_of_improvement_counts_lower_as_better_and_ties_half():
    ref = np.array([1.0, 2.0, 3.0, 4.0])
    rival = np.array([2.0, 2.0, 1.0, 5.0])  # better, tie, worse, better → 1, 0.5, 0, 1
    assert stats.improvement_scores(ref, rival).tolist() == [1.0, 0.5, 0.0, 1.0]
    pairs = pd.DataFrame({"g": "a", "seed": 0, "value_ref": ref, "value_base": rival})
    p = stats.probability_of_improvement(pairs, ["g"], 0.95).iloc[0]
    assert p["p_improve"] == pytest.approx(2.5 / 4, abs=1e-15)
    assert 0.0 <= p["p_lo"] <= p["p_improve"] <= p["p_hi"] <= 1.0
    with pytest.raises(ValueError, match="one value each per pair"):
        stats.improvement_scores([1.0], [1.0, 2.0])


def naive_stratified_percentile(x, strata, level, n, seed):
    """Independent reference: resample each stratum with replacement (numpy integers), pool, take the mean;
    percentile interval of the n means."""
    rng = np.random.default_rng(seed)
    groups = [x[strata == s] for s in pd.unique(strata)]
    drawn = np.concatenate([g[rng.integers(0, len(g), (n, len(g)))] for g in groups], axis=1)  # (n, len(x))
    return np.quantile(drawn.mean(axis=1), [(1 - level) / 2, (1 + level) / 2])


def exact_stratified_distribution(x, strata):
    """Every resample of every stratum enumerated (tiny strata): the exact bootstrap distribution of the pooled
    mean as (values, probabilities)."""
    groups = [x[strata == s] for s in pd.unique(strata)]
    per_group = [[np.sum(c) for c in itertools.product(g, repeat=len(g))] for g in groups]
    total = sum(len(g) for g in groups)
    values = np.array([sum(combo) / total for combo in itertools.product(*per_group)])
    return values, np.full(len(values), 1.0 / len(values))


def test_stratified_bootstrap_percentile_matches_the_exact_resampling_distribution():
    x = np.array([0.0, 1.0, 3.0, 10.0, 12.0, 17.0])
    strata = np.array([0, 0, 0, 1, 1, 1])  # two seeds, 3 trials each: 27 × 27 equally likely resamples
    values, _ = exact_stratified_distribution(x, strata)
    exact = np.quantile(values, [0.05, 0.95])
    lo, hi = stats.stratified_bootstrap_ci(x, strata, level=0.9, method="percentile", n_resamples=40000)
    # Monte Carlo error of a 5 % quantile from 40000 draws: about 0.1 here (the support's step is 1/6)
    assert lo == pytest.approx(exact[0], abs=0.2) and hi == pytest.approx(exact[1], abs=0.2)
    # Stratified, not pooled: a resample keeps 3 values of each seed, so the mean never reaches 0 or 17; and the
    # pooled (unstratified) resampling's interval is wider.
    pooled = stats.stratified_bootstrap_ci(x, None, level=0.9, method="percentile", n_resamples=40000)
    assert pooled[1] - pooled[0] > hi - lo + 0.5


def test_stratified_bootstrap_agrees_with_a_naive_resampler():
    x = np.arange(12.0) ** 1.5
    strata = np.repeat([3, 7], 6)
    lo, hi = stats.stratified_bootstrap_ci(x, strata, level=0.95, method="percentile", n_resamples=8000)
    ref = naive_stratified_percentile(x, strata, 0.95, 8000, seed=1)
    assert lo == pytest.approx(ref[0], abs=0.4) and hi == pytest.approx(ref[1], abs=0.4)  # MC error ≈ 0.15


def test_bootstrap_is_deterministic_and_bca_contains_the_mean():
    rng = np.random.default_rng(np.random.SeedSequence([15, 0]))
    x = rng.normal(2.0, 1.0, 30)
    strata = np.repeat([0, 1, 2], 10)
    first = stats.stratified_bootstrap_ci(x, strata)
    assert first == stats.stratified_bootstrap_ci(x, strata)  # seeded from stats.BOOTSTRAP_SEED
    assert first[0] < x.mean() < first[1]
    # Against the t interval on normal data: close (BCa of the mean ≈ t for n = 30, within a few percent).
    half = stats.ci_halfwidth(x)
    assert (first[1] - first[0]) / (2 * half) == pytest.approx(1.0, abs=0.15)


def test_bootstrap_degenerate_cases():
    assert stats.stratified_bootstrap_ci([1.0]) == (pytest.approx(np.nan, nan_ok=True),) * 2
    assert stats.stratified_bootstrap_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)
    with pytest.raises(ValueError, match="one label per value"):
        stats.stratified_bootstrap_ci([1.0, 2.0], [0])


def test_summary_rows_carry_the_robust_statistics():
    """summary_table on a hand-made 2-planner × 4-trial table: IQM per group and P(improvement) per pair as
    computed by hand from the values at t = 10 s."""
    rows = []
    ipp = [1.0, 2.0, 3.0, 10.0]
    cov = [2.0, 2.0, 5.0, 4.0]  # ipp better, tie, better, worse → P = 2.5 / 4
    for planner, values in (("ipp", ipp), ("coverage", cov)):
        for k, v in enumerate(values):
            for t, y in ((0.0, 20.0), (10.0, v)):
                rows.append(dict(experiment="e", scene="s", field="f", prior="p", planner=planner, config="",
                                 seed=0, trial=k, stem=f"{planner}{k}", pair_planner="h", pair_prior="h",
                                 t=t, trace=y, rmse=y, budget=10.0))
    summary = stats.summary_table(pd.DataFrame(rows), times=[10.0], metrics=["trace"])
    at = summary[(summary["stat"] == "value") & (summary["t"] == 10.0)].set_index(["planner", "baseline"])
    assert at.loc[("ipp", ""), "iqm"] == pytest.approx(2.5)  # mean(2, 3)
    assert at.loc[("coverage", ""), "iqm"] == pytest.approx(3.0)  # mean(2, 4)
    assert at.loc[("ipp", "coverage"), "p_improve"] == pytest.approx(0.625)
    assert at.loc[("ipp", "coverage"), "iqm"] == pytest.approx(-0.5)  # differences -1, 0, -2, 6 → mean(-1, 0)
    lo, hi = at.loc[("ipp", ""), ["boot_lo", "boot_hi"]]
    assert lo < np.mean(ipp) < hi
    assert "P=0.62" in stats.summary_markdown(summary)


def naive_stratified_iqm_percentile(x, strata, level, n, rng):
    """Independent reference, a plain loop: n times, draw each stratum's values with replacement (as many as it
    has), pool them, sort, drop the lowest and highest floor(N/4) and average the rest; the percentile interval
    of those n interquartile means."""
    groups = [list(x[strata == s]) for s in pd.unique(strata)]
    iqms = []
    for _ in range(n):
        pooled = []
        for g in groups:
            pooled += [g[int(rng.integers(0, len(g)))] for _ in range(len(g))]
        pooled.sort()
        cut = len(pooled) // 4
        middle = pooled[cut:len(pooled) - cut]
        iqms.append(sum(middle) / len(middle))
    return np.quantile(iqms, [(1 - level) / 2, (1 + level) / 2])


SKEWED = np.array([1.0, 1.2, 1.3, 1.5, 1.6, 9.0, 2.0, 2.1, 2.2, 2.6, 2.9, 14.0])  # one outlier per seed
SKEWED_STRATA = np.repeat([0, 1], 6)


def test_iqm_bootstrap_agrees_with_a_naive_loop():
    """The IQM's stratified bootstrap (the statistic the summary uses, percentile method) against the plain loop,
    each with 20000 resamples from its own seeded generator: agreement within Monte Carlo error (over 8 seeds the
    loop's 2.5 % / 97.5 % quantiles (1.71, 4.51) have standard errors 0.006 / 0.014; tolerance 0.07, about 3.5
    standard errors of a difference of two such estimates)."""
    lo, hi = stats.stratified_bootstrap_ci(SKEWED, SKEWED_STRATA, level=0.95, method="percentile",
                                           n_resamples=20000, statistic=robust._pooled_iqm)
    ref = naive_stratified_iqm_percentile(SKEWED, SKEWED_STRATA, 0.95, 20000, np.random.default_rng(5))
    assert lo == pytest.approx(ref[0], abs=0.07) and hi == pytest.approx(ref[1], abs=0.07)
    # the mean's interval is another one: the outliers pull it far above the IQM's
    mean_lo, mean_hi = stats.stratified_bootstrap_ci(SKEWED, SKEWED_STRATA, level=0.95, method="percentile",
                                                     n_resamples=20000)
    assert mean_hi > hi + 1.0


def test_pooled_iqm_is_the_iqm_of_the_strata_together():
    a, b = SKEWED[:6], SKEWED[6:]
    assert robust._pooled_iqm(a, b) == pytest.approx(stats.iqm(SKEWED), abs=1e-15)
    batch = np.stack([SKEWED[::-1], SKEWED])  # vectorised over a leading axis, as scipy.stats.bootstrap calls it
    assert np.allclose(robust._pooled_iqm(batch[:, :6], batch[:, 6:]), [stats.iqm(SKEWED)] * 2, rtol=0, atol=1e-15)


def test_the_summary_prints_the_iqm_with_its_own_interval():
    """Each statistic its own interval (the summary printed the IQM with the mean's bootstrap CI): the robust cell
    is IQM [the IQM's stratified BCa CI], both numbers as stats computes them from the values, and the CSV keeps
    the mean's CI apart."""
    rows = [dict(experiment="e", scene="s", field="f", prior="p", planner="ipp", config="", seed=int(s), trial=k,
                 stem=f"ipp{k}", pair_planner="h", pair_prior="h", t=t, trace=y, rmse=y, budget=10.0)
            for k, (v, s) in enumerate(zip(SKEWED, SKEWED_STRATA, strict=True)) for t, y in ((0.0, 20.0), (10.0, v))]
    summary = stats.summary_table(pd.DataFrame(rows), times=[10.0], metrics=["trace"])
    row = summary[(summary["stat"] == "value") & (summary["t"] == 10.0)].iloc[0]
    iqm_ci = stats.stratified_bootstrap_ci(SKEWED, SKEWED_STRATA, 0.95, statistic=robust._pooled_iqm)
    mean_ci = stats.stratified_bootstrap_ci(SKEWED, SKEWED_STRATA, 0.95)
    assert row["iqm"] == pytest.approx(stats.iqm(SKEWED), abs=1e-15)
    assert (row["iqm_lo"], row["iqm_hi"]) == iqm_ci and (row["boot_lo"], row["boot_hi"]) == mean_ci
    assert iqm_ci[0] <= row["iqm"] <= iqm_ci[1] and mean_ci[1] > iqm_ci[1]  # not the mean's interval
    text = stats.summary_markdown(summary)
    assert f"{row['iqm']:.4g} [{iqm_ci[0]:.4g}, {iqm_ci[1]:.4g}]" in text
    assert f"[{mean_ci[0]:.4g}, " not in text.split("Robust:")[1]
    assert "CI of the IQM" in text
