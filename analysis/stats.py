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

from .load import ARM_COLUMN, CHOICES, GROUP, PAIR_DIMENSIONS, arms_agree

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
    """The merged pairs whose arms agree on every setting both record (:func:`analysis.load.arms_agree`)."""
    left, right = f"{ARM_COLUMN}_ref", f"{ARM_COLUMN}_base"
    combos = pairs[[left, right]].drop_duplicates()
    agree = {(a, b) for a, b in zip(combos[left], combos[right], strict=True) if arms_agree(a, b, by)}
    keep = [(a, b) in agree for a, b in zip(pairs[left], pairs[right], strict=True)]
    return pairs[np.asarray(keep, dtype=bool)].drop(columns=[left, right])


def paired_differences(
    values: pd.DataFrame,
    reference: str = "ipp",
    baselines: Sequence[str] = ("coverage", "random"),
    level: float = 0.95,
    by: str = "planner",
    robust: bool = False,
) -> pd.DataFrame:
    """Per-trial differences reference − baseline (two values of `by`), matched one-to-one on `match_columns(by)`
    (+ metric, stat, t) where their arms agree (:func:`analysis.load.arms_agree`), then mean ± CI per pair of
    groups; with ``robust`` also :data:`ROBUST` of the differences and p_improve, p_lo, p_hi
    (:func:`probability_of_improvement`, P(reference < baseline)).

    values: output of `trial_values`. Returns GROUP (with `by` = reference, `config` its label), baseline,
    baseline_config, metric, stat, t, n (pairs), mean, std, half; empty when no baseline has matching trials.
    Raises ValueError when a trial of one group would pair with several trials of another (the same trial twice
    in `values`): n must count trials, never products of them.
    """
    match = match_columns(by)
    _require(values, [*match, "config", "metric", "stat", "t", "value"], "paired_differences")
    on = [*match, "metric", "stat", "t"]
    arms = [ARM_COLUMN] if ARM_COLUMN in values else []  # hand-built tables without it: the pair hash alone
    side = [*on, "config", "value", *arms]
    ref = values[values[by] == reference][side]
    frames = []
    for base in baselines:
        other = values[values[by] == base][side]
        pairs = ref.merge(other, on=on, suffixes=("_ref", "_base"))
        if arms:
            pairs = _agreeing(pairs, by)
        comparison = [*on, "config_ref", "config_base"]
        repeated = pairs[pairs.duplicated(comparison, keep=False)]
        if len(repeated):
            r = repeated.iloc[0]
            raise ValueError(f"paired differences {reference} − {base}: seed {r['seed']} trial {r['trial']} of "
                             f"{' · '.join(str(r[c]) for c in CHOICES if c != by)} appears more than once in one "
                             "group, so it would pair many-to-many; keep one record per trial")
        if len(pairs):
            pairs["value"] = pairs["value_ref"] - pairs["value_base"]
            frames.append(pairs.rename(columns={"config_ref": "config", "config_base": "baseline_config"})
                          .assign(**{by: reference, "baseline": base}))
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


# --- robust statistics: stratified bootstrap, interquartile mean, probability of improvement ---------------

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
    reference: str = "ipp",
    baselines: Sequence[str] = ("coverage", "random"),
    metrics: Sequence[str] = METRICS,
) -> pd.DataFrame:
    """The summary: per group mean ± CI of each metric at the chosen times and of its normalised area (rows with
    baseline ""), then the paired differences reference − baseline (baseline = its name).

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


METRIC_LABELS = {"trace": "Tr(P)", "rmse": "RMSE", "nll": "NLL"}


def _cell(mean: float, half: float, n: int) -> str:
    if not np.isfinite(mean):
        return "–"
    return f"{mean:.4g} ± {half:.2g}" if np.isfinite(half) else f"{mean:.4g} (n={n})"


def _column(metric: str, stat: str, t: float, diff: bool) -> str:
    name = ("Δ" if diff else "") + METRIC_LABELS.get(metric, metric)
    return f"{name} area" if stat == "area" else f"{name} @{t:g} s"


def _fallback_cell(total: float, trials: float) -> str:
    if not np.isfinite(total):
        return "not recorded"
    return f"{total:.0f} in {trials:.0f} trials" if total else "0"


def _robust_cell(row: pd.Series) -> str:
    """IQM [the IQM's bootstrap lo, hi] (+ P(better) on paired rows), or "–"."""
    if not np.isfinite(row.get("iqm", np.nan)):
        return "–"
    text = f"{row['iqm']:.4g}"
    if np.isfinite(row["iqm_lo"]):
        text += f" [{row['iqm_lo']:.4g}, {row['iqm_hi']:.4g}]"
    if np.isfinite(row.get("p_improve", np.nan)):
        text += f" P={row['p_improve']:.2f}" + (f" [{row['p_lo']:.2f}, {row['p_hi']:.2f}]"
                                                 if np.isfinite(row["p_lo"]) else "")
    return text


def _markdown(df: pd.DataFrame, index: list[str], diff: bool, robust: bool = False) -> str:
    """One table: a row per group (or pair of groups), a column per (metric, stat, t); cells mean ± CI, or with
    ``robust`` :func:`_robust_cell`."""
    df = df.copy()
    for col in ("config", "baseline_config"):
        if col in df:
            df[col] = df[col].fillna("").astype(str)
    # The settings labels only where some group has one (a single-setting sweep keeps the old table).
    index = [c for c in index if c not in ("config", "baseline_config") or (df[c] != "").any()]
    df = df.assign(col=[_column(m, s, t, diff) for m, s, t in zip(df["metric"], df["stat"], df["t"], strict=True)])
    if robust:
        df = df.assign(cell=[_robust_cell(r) for _, r in df.iterrows()])
    else:
        df = df.assign(cell=[_cell(m, h, n) for m, h, n in zip(df["mean"], df["half"], df["n"], strict=True)])
    order = list(dict.fromkeys(df.sort_values(["metric", "stat", "t"], ascending=[False, False, True])["col"]))
    wide = df.pivot_table(index=index, columns="col", values="cell", aggfunc="first", sort=True)[order]
    n = df.groupby(index, sort=True)["n"].max().rename("n")
    wide = wide.join(n)
    head = [*index, "n", *order]
    if not diff and not robust and "fallbacks" in df:
        first = df.groupby(index, sort=True)[["fallbacks", "fallback_trials"]].first()
        wide["fallbacks"] = [_fallback_cell(a, b) for a, b in zip(first["fallbacks"], first["fallback_trials"],
                                                                   strict=True)]
        head.append("fallbacks")
    wide = wide.reset_index().fillna("")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(str(r[c]) for c in head) + " |" for _, r in wide.iterrows()]
    return "\n".join(lines)


def summary_markdown(summary: pd.DataFrame, notes: Sequence[str] = ()) -> str:
    """The summary as markdown, per (experiment, scene) (their times differ with the budget): a table of mean ± CI
    per group, then one of the paired differences (if any). ``notes`` (:func:`analysis.load.notes`: skipped
    files, mixed provenance) come first, one "**warning:**" line each."""
    level = summary["level"].iloc[0] if len(summary) else 0.95
    text = [f"**warning:** {note}" for note in notes] + ([""] if notes else [])
    text += [f"Mean ± {level:.0%} CI half-width (Student t, n − 1 dof); area = time-average over [0, T] / value "
             "at t = 0. Paired rows: per-trial planner − baseline (< 0: planner lower)."]
    is_diff = summary["baseline"].fillna("") != ""
    robust = "iqm" in summary and summary["iqm"].notna().any()
    for (experiment, scene), part in summary.groupby(["experiment", "scene"], sort=True):
        diff = is_diff[part.index]
        text += ["", f"### {experiment} · {scene}", "",
                 _markdown(part[~diff], ["field", "prior", "planner", "config"], False)]
        if diff.any():
            index = ["field", "prior", "planner", "config", "baseline", "baseline_config"]
            text += ["", _markdown(part[diff], index, diff=True)]
        if robust:
            text += ["", f"Robust: interquartile mean [stratified bootstrap {level:.0%} CI of the IQM (BCa, "
                     f"{BOOTSTRAP_RESAMPLES} resamples within each seed, seed {BOOTSTRAP_SEED}); the mean's own "
                     "bootstrap CI is in summary.csv (boot_lo, boot_hi)]; paired rows: "
                     "IQM of the differences and P = probability of improvement P(planner < baseline) per paired "
                     "trial [percentile bootstrap CI].", "",
                     _markdown(part[~diff], ["field", "prior", "planner", "config"], False, robust=True)]
            if diff.any():
                text += ["", _markdown(part[diff], index, diff=True, robust=True)]
    return "\n".join(text) + "\n"
