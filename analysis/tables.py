"""The summary table as Markdown (``summary.md``): mean ± CI per group, paired differences, robust statistics.

Reads the tidy table of :func:`analysis.stats.summary_table` (SUMMARY_COLUMNS) and nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from .robust import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED

METRIC_LABELS = {"trace": "Tr(P)", "rmse": "RMSE", "nll": "NLL"}


def _cell(mean: float, half: float, n: int) -> str:
    if not np.isfinite(mean):
        return "–"
    if n == 0:  # a computed value, no trials (planner "bound": analysis.bound)
        return f"{mean:.4g} (computed)"
    return f"{mean:.4g} ± {half:.2g}" if np.isfinite(half) else f"{mean:.4g} (n={n})"


def _column(metric: str, stat: str, t: float, diff: bool) -> str:
    name = ("Δ" if diff else "") + METRIC_LABELS.get(metric, metric)
    return f"{name} area" if stat == "area" else f"{name} @{t:g} s"


def _fallback_cell(total: float, trials: float, n: int | None = None) -> str:
    """``9 in 7 trials``, ``0``, ``not recorded``; ``–`` for a row of no trials (n = 0: a computed bound)."""
    if n == 0:
        return "–"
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
        wide["fallbacks"] = [_fallback_cell(a, b, k) for a, b, k in zip(first["fallbacks"], first["fallback_trials"],
                                                                         n.reindex(first.index), strict=True)]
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
