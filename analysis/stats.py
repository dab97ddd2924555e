"""Zero-order-hold resampling, Student-t confidence bands, the summary table and paired differences.

All tables here are tidy pandas DataFrames. Trials are identified by GROUP + (seed, trial) (+ stem when the
records come from `analysis.load.load_results`); curves are per GROUP, which includes `config`, the label of the
trials' settings (`analysis.load.label_configs`): trials of different settings are never averaged together.
Paired differences are one-to-one by (seed, trial) between groups whose settings differ only in the compared
config group (`pair_<planner|prior>` columns, then :func:`analysis.load.arms_agree` on the settings both arms
record); anything else raises.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import pandas as pd
from scipy import stats as sps

from . import arms
from .load import ARM_COLUMN, CHOICES, GROUP, PAIR_DIMENSIONS, arms_agree
from .robust import (  # noqa: F401  (re-exported: analysis.stats is where callers have always found them)
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    ROBUST,
    STRATUM,
    _robust,
    bootstrap_rng,
    improvement_scores,
    iqm,
    probability_of_improvement,
    stratified_bootstrap_ci,
)
from .settings import varied_leaves
from .tables import METRIC_LABELS, summary_markdown  # noqa: F401  (re-exported)

METRICS = ("trace", "rmse")
DEFAULT_TIMES = (30.0, 60.0, 120.0)
PER_TRIAL = ["stem", *(f"pair_{d}" for d in PAIR_DIMENSIONS), ARM_COLUMN]
"""Per-trial columns that `trial_keys` carries along when present (functions of the trial, so grouping by them
changes nothing)."""


COMPARED_GROUPS = tuple(d for d, keys in PAIR_DIMENSIONS.items() if keys == (d,))
"""The config groups a paired comparison here varies (planner, prior)."""


def match_columns(by: str = "planner") -> list[str]:
    """Paired comparisons of `by` (planner or prior) match trials on these: the other choices, seed, trial and
    `pair_<by>`, the trial's settings without the `by` group's keys and the options (which
    :func:`paired_differences` compares where both arms record them). Common random numbers make trial i of every
    planner see the same field and noise streams; the settings key keeps a budget=60 trial from pairing with a
    budget=120 one."""
    if by not in COMPARED_GROUPS:
        raise ValueError(f"by={by!r}, expected one of {', '.join(COMPARED_GROUPS)}")
    return [*(c for c in CHOICES if c != by), "seed", "trial", f"pair_{by}"]


def _require(df: pd.DataFrame, columns: Sequence[str], what: str) -> None:
    missing = [c for c in columns if c not in df]
    if missing:
        raise ValueError(f"{what}: missing columns {missing} (tables from analysis.load.load_results have them)")


def trial_keys(df: pd.DataFrame) -> list[str]:
    """Columns identifying one trial in `df`: GROUP + seed + trial (+ PER_TRIAL columns when present)."""
    _require(df, [*GROUP, "seed", "trial"], "records")
    return [*GROUP, "seed", "trial", *(c for c in PER_TRIAL if c in df)]


def zoh(t: Sequence[float], y: Sequence[float], grid: Sequence[float]) -> np.ndarray:
    """Zero-order hold: y at each grid time g is the value of the last record with t <= g (NaN before the first).

    t, y: (R,) records (any order; ties keep input order, the later one wins); grid: (G,) → (G,) float64.
    """
    t, y, grid = (np.asarray(a, dtype="float64") for a in (t, y, grid))
    order = np.argsort(t, kind="stable")
    t, y = t[order], y[order]
    idx = np.searchsorted(t, grid, side="right") - 1
    out = np.full(grid.shape, np.nan)
    ok = idx >= 0
    out[ok] = y[idx[ok]]
    return out


def zoh_mean(t: Sequence[float], y: Sequence[float], horizon: float) -> float:
    """Time-average of the ZOH step curve over [0, horizon]: the exact integral / horizon.

    The last record holds until the horizon (a trial that stopped early keeps its final map). NaN when the curve
    is undefined somewhere on [0, horizon] (first record after 0) or horizon <= 0.
    """
    t, y = np.asarray(t, dtype="float64"), np.asarray(y, dtype="float64")
    order = np.argsort(t, kind="stable")
    t, y = t[order], y[order]
    if horizon <= 0 or len(t) == 0 or t[0] > 0:
        return float("nan")
    starts = np.clip(t, 0.0, horizon)
    ends = np.clip(np.append(t[1:], np.inf), 0.0, horizon)
    return float(np.sum(y * (ends - starts)) / horizon)


def normalised_area(t: Sequence[float], y: Sequence[float], horizon: float) -> float:
    """Normalised area under the ZOH curve: its time-average over [0, horizon] divided by its value at t = 0
    (1 = no reduction; smaller = faster reduction). t, y: (R,)."""
    y0 = zoh(t, y, [0.0])[0]
    return float(zoh_mean(t, y, horizon) / y0) if np.isfinite(y0) and y0 != 0 else float("nan")


def time_grid(horizon: float, step: float = 1.0) -> np.ndarray:
    """Grid 0, step, 2·step, … < horizon, then horizon itself: (G,) float64."""
    if step <= 0:
        raise ValueError("step must be > 0")
    return np.append(np.arange(0.0, horizon, step), float(horizon))


def clip_times(times: Iterable[float], horizon: float) -> list[float]:
    """Requested times clipped to [0, horizon], sorted, duplicates removed (e.g. 30, 60, 120 with a 100 s budget →
    30, 60, 100)."""
    return sorted({float(min(max(t, 0.0), horizon)) for t in times})


def horizons(records: pd.DataFrame) -> dict[tuple, float]:
    """Horizon T per GROUP tuple: the largest metadata budget of its trials, else (no `budget` known) its last t."""
    _require(records, GROUP, "records")
    out = {}
    for key, g in records.groupby(GROUP, sort=True):
        budget = g["budget"].max() if "budget" in g else np.nan
        out[key] = float(budget) if np.isfinite(budget) else float(g["t"].max())
    return out


def resample(records: pd.DataFrame, step: float = 1.0, metrics: Sequence[str] = METRICS) -> pd.DataFrame:
    """Each trial's metrics on its group's grid `time_grid(T, step)` by zero-order hold.

    records: the load_results table. Returns one row per (trial, grid time): trial_keys + t + metrics.
    """
    keys = trial_keys(records)
    frames = []
    for gkey, group in records.groupby(GROUP, sort=True):
        grid = time_grid(horizons(group)[gkey], step)
        for tkey, trial in group.groupby(keys, sort=True):
            frame = pd.DataFrame({"t": grid, **{m: zoh(trial["t"], trial[m], grid) for m in metrics}})
            frames.append(frame.assign(**dict(zip(keys, tkey, strict=True))))
    return pd.concat(frames, ignore_index=True)[[*keys, "t", *metrics]]


def t_factor(n: np.ndarray | int, level: float = 0.95) -> np.ndarray:
    """Two-sided Student-t quantile t.ppf((1 + level) / 2, n − 1); NaN where n < 2."""
    n = np.asarray(n, dtype="float64")
    with np.errstate(invalid="ignore"):
        return np.where(n >= 2, sps.t.ppf(0.5 + level / 2.0, np.maximum(n - 1, 1)), np.nan)


def ci_halfwidth(x: Sequence[float], level: float = 0.95) -> float:
    """Half-width of the Student-t confidence interval of the mean of x (NaNs dropped):
    t.ppf((1 + level)/2, n − 1) · std(x, ddof=1) / √n; NaN when n < 2."""
    x = np.asarray(x, dtype="float64")
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return float("nan")
    return float(t_factor(len(x), level) * np.std(x, ddof=1) / np.sqrt(len(x)))


def _agg(df: pd.DataFrame, by: list[str], value: str, level: float) -> pd.DataFrame:
    """n, mean, std (ddof=1) and CI half-width of `value` per `by`."""
    g = df.groupby(by, sort=True)[value]
    out = g.agg(n="count", mean="mean", std="std").reset_index()
    out["half"] = t_factor(out["n"].to_numpy(), level) * out["std"] / np.sqrt(out["n"])
    out["n"] = out["n"].astype("int64")
    return out


def band(resampled: pd.DataFrame, metrics: Sequence[str] = METRICS, level: float = 0.95) -> pd.DataFrame:
    """Mean and Student-t confidence band per group and grid time.

    resampled: output of `resample`. Returns one row per (group, metric, t): GROUP + metric, t, n, mean, std,
    half, lo, hi (half/lo/hi NaN when n < 2).
    """
    long = resampled.melt(id_vars=[*GROUP, "t"], value_vars=list(metrics), var_name="metric")
    out = _agg(long, [*GROUP, "metric", "t"], "value", level)
    out["lo"], out["hi"] = out["mean"] - out["half"], out["mean"] + out["half"]
    return out


def trial_values(
    records: pd.DataFrame, times: Iterable[float] = DEFAULT_TIMES, metrics: Sequence[str] = METRICS
) -> pd.DataFrame:
    """Per-trial scalars: each metric's ZOH value at the requested times (clipped to the group's horizon T), and
    its normalised area over [0, T].

    Returns one row per (trial, metric, stat, t): trial_keys + metric, stat ("value" | "area"), t (the time; T
    for "area"), value.
    """
    keys, times = trial_keys(records), list(times)
    rows = []
    for gkey, group in records.groupby(GROUP, sort=True):
        horizon = horizons(group)[gkey]
        at = clip_times(times, horizon)
        for tkey, trial in group.groupby(keys, sort=True):
            base = dict(zip(keys, tkey, strict=True))
            for m in metrics:
                vals = zoh(trial["t"], trial[m], at)
                pts = zip(at, vals, strict=True)
                rows += [{**base, "metric": m, "stat": "value", "t": g, "value": v} for g, v in pts]
                area = normalised_area(trial["t"], trial[m], horizon)
                rows.append({**base, "metric": m, "stat": "area", "t": horizon, "value": area})
    return pd.DataFrame(rows)


def summarise(values: pd.DataFrame, level: float = 0.95, robust: bool = False) -> pd.DataFrame:
    """Mean ± CI half-width of the per-trial scalars per group.

    values: output of `trial_values`. Returns GROUP + metric, stat, t, n, mean, std, half; with ``robust`` also
    :data:`ROBUST` (:func:`iqm` with its own stratified bootstrap CI, and the mean's; strata = seeds).
    """
    by = [*GROUP, "metric", "stat", "t"]
    out = _agg(values, by, "value", level)
    return out.merge(_robust(values, by, level), on=by, how="left") if robust else out


def _agreeing(pairs: pd.DataFrame, by: str) -> pd.DataFrame:
    """The merged pairs whose arms agree (:func:`analysis.load.arms_agree`) on every setting both record and both
    vary: a setting both arms sweep (options.max_range=12,16) pairs like with like, while one each arm holds at a
    single value is that arm's own (ipp's iterations=45 and the global planner's 20 are their defaults, not a
    mismatch), so its one configuration pairs with each of the other's."""
    left, right = f"{ARM_COLUMN}_ref", f"{ARM_COLUMN}_base"
    combos = pairs[[left, right]].drop_duplicates()
    swept = varied_leaves(combos[left]) & varied_leaves(combos[right])
    agree = {(a, b) for a, b in zip(combos[left], combos[right], strict=True) if arms_agree(a, b, by, swept)}
    keep = [(a, b) in agree for a, b in zip(pairs[left], pairs[right], strict=True)]
    return pairs[np.asarray(keep, dtype=bool)].drop(columns=[left, right])


def pairs_of(names: Iterable[str], by: str, reference: str | None = None,
             baselines: Sequence[str] | None = None) -> list[tuple[str, str]]:
    """The (reference, baseline) pairs of ``by`` values to compare among ``names``: every pair of
    :func:`analysis.arms.pairs` (the earlier in :func:`analysis.arms.order` first) when ``reference`` is None;
    else ``reference`` against each of ``baselines`` (default: every other name)."""
    if reference is None:
        if baselines is not None:
            raise ValueError("baselines without a reference: give both, or neither for every pair")
        return arms.pairs(names, by)
    others = [n for n in arms.order(names, by) if n != reference] if baselines is None else list(baselines)
    return [(reference, base) for base in others]


def paired_differences(
    values: pd.DataFrame,
    reference: str | None = None,
    baselines: Sequence[str] | None = None,
    level: float = 0.95,
    by: str = "planner",
    robust: bool = False,
) -> pd.DataFrame:
    """Per-trial differences reference − baseline (two values of `by`), matched one-to-one on `match_columns(by)`
    (+ metric, stat, t) where their arms agree (:func:`analysis.load.arms_agree`), then mean ± CI per pair of
    groups; with ``robust`` also :data:`ROBUST` of the differences and p_improve, p_lo, p_hi
    (:func:`probability_of_improvement`, P(reference < baseline)). The pairs are :func:`pairs_of` the values of
    `by` in `values`: by default every pair of them (a user's planner is compared like the built-ins).

    values: output of `trial_values`. Returns GROUP (with `by` = reference, `config` its label), baseline,
    baseline_config, metric, stat, t, n (pairs), mean, std, half; empty when no baseline has matching trials.
    Raises ValueError when a trial of one group would pair with several trials of another (the same trial twice
    in `values`): n must count trials, never products of them.
    """
    match = match_columns(by)
    _require(values, [*match, "config", "metric", "stat", "t", "value"], "paired_differences")
    on = [*match, "metric", "stat", "t"]
    arm_columns = [ARM_COLUMN] if ARM_COLUMN in values else []  # hand-built tables without it: the pair hash alone
    side = [*on, "config", "value", *arm_columns]
    frames = []
    for mine, base in pairs_of(values[by].unique(), by, reference, baselines):
        ref = values[values[by] == mine][side]
        other = values[values[by] == base][side]
        pairs = ref.merge(other, on=on, suffixes=("_ref", "_base"))
        if arm_columns:
            pairs = _agreeing(pairs, by)
        comparison = [*on, "config_ref", "config_base"]
        repeated = pairs[pairs.duplicated(comparison, keep=False)]
        if len(repeated):
            r = repeated.iloc[0]
            raise ValueError(f"paired differences {mine} − {base}: seed {r['seed']} trial {r['trial']} of "
                             f"{' · '.join(str(r[c]) for c in CHOICES if c != by)} appears more than once in one "
                             "group, so it would pair many-to-many; keep one record per trial")
        if len(pairs):
            pairs["value"] = pairs["value_ref"] - pairs["value_base"]
            frames.append(pairs.rename(columns={"config_ref": "config", "config_base": "baseline_config"})
                          .assign(**{by: mine, "baseline": base}))
    cols = [*GROUP, "baseline", "baseline_config", "metric", "stat", "t"]
    extra = [*ROBUST, "p_improve", "p_lo", "p_hi"] if robust else []
    if not frames:
        return pd.DataFrame(columns=[*cols, "n", "mean", "std", "half", *extra])
    pairs = pd.concat(frames, ignore_index=True)
    out = _agg(pairs, cols, "value", level)
    if robust:
        out = out.merge(_robust(pairs, cols, level), on=cols, how="left")
        out = out.merge(probability_of_improvement(pairs, cols, level), on=cols, how="left")
    return out


def fallback_counts(records: pd.DataFrame) -> pd.DataFrame:
    """Per group (GROUP): `fallbacks`, the planner fallbacks summed over its trials, and `fallback_trials`, the
    trials with any (both NaN when a trial of the group did not record its count)."""
    _require(records, [*GROUP, "stem", "fallbacks"], "fallback_counts")
    trials = records.drop_duplicates("stem")
    out = trials.groupby(GROUP, sort=True)["fallbacks"].agg(
        fallbacks=lambda f: f.sum() if f.notna().all() else np.nan,
        fallback_trials=lambda f: (f > 0).sum() if f.notna().all() else np.nan).reset_index()
    return out


SUMMARY_COLUMNS = [*GROUP, "baseline", "baseline_config", "metric", "stat", "t", "n", "mean", "half", "std", "level",
                   "fallbacks", "fallback_trials", *ROBUST, "p_improve", "p_lo", "p_hi"]


def summary_table(
    records: pd.DataFrame,
    times: Iterable[float] = DEFAULT_TIMES,
    level: float = 0.95,
    reference: str | None = None,
    baselines: Sequence[str] | None = None,
    metrics: Sequence[str] = METRICS,
) -> pd.DataFrame:
    """The summary: per group mean ± CI of each metric at the chosen times and of its normalised area (rows with
    baseline ""), then the paired differences planner − baseline (baseline = its name) of every pair of planners
    in the records (:func:`pairs_of`; ``reference`` / ``baselines`` restrict them).

    Returns SUMMARY_COLUMNS; `half` is the CI half-width at `level` (NaN for n < 2); `fallbacks` and
    `fallback_trials` (`fallback_counts`, on the group rows only; NaN on paired rows and where not recorded);
    `iqm`, `iqm_lo`, `iqm_hi` (interquartile mean and the stratified bootstrap CI of the IQM at `level`) and
    `boot_lo`, `boot_hi` (the stratified bootstrap CI of the mean) on every row;
    `p_improve`, `p_lo`, `p_hi` (probability that the reference is lower than the baseline, per paired trial, and
    its bootstrap CI) on the paired rows.
    """
    values = trial_values(records, times, metrics)
    absolute = summarise(values, level, robust=True).assign(baseline="", baseline_config="")
    if "fallbacks" in records:
        absolute = absolute.merge(fallback_counts(records), on=GROUP, how="left")
    diffs = paired_differences(values, reference, baselines, level, robust=True)
    parts = [absolute] + ([diffs] if len(diffs) else [])
    out = pd.concat(parts, ignore_index=True).assign(level=level).reindex(columns=SUMMARY_COLUMNS)
    out["n"] = out["n"].astype("int64")
    return out
