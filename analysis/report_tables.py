"""The sweep report's HTML tables, every number by the one rule of :mod:`analysis.numbers`: the claims with
coloured verdicts (one collapsible group per figure), the summary (one collapsible group per experiment · scene:
mean ± CI per group, the paired differences with their probability of improvement, the robust statistics), and
plain tables (safety, run metadata).

Reads the tidy tables of :func:`analysis.claims.evaluate` and :func:`analysis.stats.summary_table` only.
"""

from __future__ import annotations

import html
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from . import claims, stats
from .numbers import MISSING, format_interval, format_mean_ci, format_number

VERDICT_CLASS = {"holds": "holds", "fails": "fails", "inconclusive": "inconclusive",
                 claims.BY_CONSTRUCTION: "construction"}
"""CSS class (analysis/report.css) of each verdict's badge."""


def esc(value) -> str:
    return html.escape(str(value))


def cell(value) -> str:
    """A table cell's text: a float by the number rule, an integer as is, anything else as text."""
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        return f"{value:.0f}" if float(value).is_integer() else format_number(value)  # a count stored as float: "3"
    if value is None or value is pd.NA or value is pd.NaT:
        return MISSING
    return str(value)


def is_number(value) -> bool:
    return isinstance(value, int | float | np.number) and not isinstance(value, bool | np.bool_)


def table(df: pd.DataFrame, classes: str = "", numeric: Sequence[str] = ()) -> str:
    """Any DataFrame as an HTML table, cells by :func:`cell`; numbers, and the cells of the ``numeric`` columns
    (numbers already formatted as text), right-aligned."""
    head = "".join(f"<th>{esc(c)}</th>" for c in df.columns)
    rows = []
    for values in df.itertuples(index=False):
        tds = [f'<td class="num">{esc(cell(v))}</td>' if is_number(v) or column in numeric
               else f"<td>{esc(cell(v))}</td>" for column, v in zip(df.columns, values, strict=True)]
        rows.append("<tr>" + "".join(tds) + "</tr>")
    return f'<table class="{classes}"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def badge(verdict: str) -> str:
    return f'<span class="verdict {VERDICT_CLASS.get(verdict, "inconclusive")}">{esc(verdict)}</span>'


def group(title: str, content: str, open_: bool = True, count: str = "") -> str:
    """A collapsible group (<details>): open by default (printing opens the closed ones, report.py's script)."""
    extra = f' <span class="count">{esc(count)}</span>' if count else ""
    return f'<details{" open" if open_ else ""}><summary>{esc(title)}{extra}</summary>{content}</details>'


# --- claims ---------------------------------------------------------------------------------------------------


def verdict_counts(table_: pd.DataFrame) -> str:
    """The badges with their counts, the claims' one-line overview."""
    counts = table_["verdict"].value_counts() if len(table_) else pd.Series(dtype="int64")
    return " ".join(f"{badge(v)} × {int(counts.get(v, 0))}" for v in (*claims.VERDICTS, claims.BY_CONSTRUCTION)
                    if v in claims.VERDICTS or counts.get(v, 0))


CLAIM_NUMBERS = ("Δ mean ± CI", "CI [lo, hi]", "n")
"""The claims table's number columns (right-aligned)."""


def claims_rows(part: pd.DataFrame) -> str:
    head = ["verdict", "claim", "metric", "stat", "Δ mean ± CI", "CI [lo, hi]", "n", "group"]
    rows = []
    for _, r in part.iterrows():
        values = [badge(r["verdict"]), esc(r["claim"]), esc(stats.METRIC_LABELS.get(r["metric"], r["metric"])),
                  esc(claims.stat_label(r["stat"], r["t"])), esc(format_mean_ci(r["mean"], r["half"])),
                  esc(format_interval(r["mean"], r["lo"], r["hi"])), esc(r["n"]), esc(claims.group_label(r))]
        rows.append(f'<tr class="{VERDICT_CLASS.get(r["verdict"], "")}">'
                    + "".join(f'<td class="num">{v}</td>' if head[i] in CLAIM_NUMBERS else f"<td>{v}</td>"
                              for i, v in enumerate(values)) + "</tr>")
    return ('<table class="claims"><thead><tr>' + "".join(f"<th>{h}</th>" for h in head) + "</tr></thead><tbody>"
            + "".join(rows) + "</tbody></table>")


def claims_html(table_: pd.DataFrame, undefined: int) -> str:
    """The verdict overview, then one open group per figure (the verdicts first, the by-construction claims in
    their own closed group), then :func:`analysis.claims.footer`."""
    if not len(table_):
        return "<p>No claim is testable in these records (no pair of planners or priors with matching trials).</p>"
    parts = [f'<p class="overview">{verdict_counts(table_)}</p>']
    apart = table_["verdict"] == claims.BY_CONSTRUCTION
    for figure, part in table_[~apart].groupby("figure", sort=True):
        counts = part["verdict"].value_counts()
        parts.append(group(f"{figure}", claims_rows(part),
                           count=", ".join(f"{n} {v}" for v, n in counts.items())))
    if apart.any():
        parts.append(group(claims.CONSTRUCTION_HEAD, claims_rows(table_[apart]), open_=False,
                           count=f"{int(apart.sum())} claims"))
    parts.append(f"<p>{esc(claims.footer(table_, undefined))}</p>")
    return "\n".join(parts)


# --- summary --------------------------------------------------------------------------------------------------


def column_name(metric: str, stat: str, t: float, diff: bool) -> str:
    name = ("Δ" if diff else "") + stats.METRIC_LABELS.get(metric, metric)
    return f"{name} area" if stat == "area" else f"{name} @{t:g} s"


def pivot(df: pd.DataFrame, index: list[str], diff: bool, text: Callable[[pd.Series], str]) -> str:
    """One HTML table: a row per group (or pair), a column per (metric, stat, t), cells ``text(row)``; the
    settings-label columns only where some row has a label."""
    df = df.copy()
    for col in ("config", "baseline_config"):
        if col in df:
            df[col] = df[col].fillna("").astype(str)
    index = [c for c in index if c not in ("config", "baseline_config") or (df[c] != "").any()]
    df["col"] = [column_name(m, s, t, diff) for m, s, t in zip(df["metric"], df["stat"], df["t"], strict=True)]
    df["cell"] = [text(r) for _, r in df.iterrows()]
    order = list(dict.fromkeys(df.sort_values(["metric", "stat", "t"], ascending=[False, False, True])["col"]))
    wide = df.pivot_table(index=index, columns="col", values="cell", aggfunc="first", sort=True)[order]
    wide = wide.join(df.groupby(index, sort=True)["n"].max()).reset_index().fillna(MISSING)
    return table(wide[[*index, "n", *order]], "summary")


def mean_cell(r: pd.Series) -> str:
    return format_mean_ci(r["mean"], r["half"])


def paired_cell(r: pd.Series) -> str:
    """"Δ mean ± CI, P=0.83": P the probability of improvement per paired trial (two decimals: a share)."""
    p = r.get("p_improve", np.nan)
    return format_mean_ci(r["mean"], r["half"]) + (f", P={p:.2f}" if np.isfinite(p) else "")


def robust_cell(r: pd.Series) -> str:
    """IQM [its bootstrap CI] at the IQM's decimal place."""
    if not np.isfinite(r.get("iqm", np.nan)):
        return MISSING
    bounds = format_interval(r["iqm"], r["iqm_lo"], r["iqm_hi"])
    return format_mean_ci(r["iqm"], np.nan) + ("" if bounds == MISSING else f" {bounds}")


GROUP_INDEX = ["field", "prior", "planner", "config"]
PAIR_INDEX = [*GROUP_INDEX, "baseline", "baseline_config"]


def summary_html(summary: pd.DataFrame, level: float) -> str:
    """Per (experiment, scene) an open group: mean ± CI per group, the paired differences (planner − baseline,
    with P = probability of improvement), and, closed, the robust statistics (IQM and bootstrap CIs)."""
    intro = (f"<p>Mean ± {level:.0%} CI half-width (Student t, n − 1 dof); area = time-average over [0, T] / value "
             "at t = 0. Paired rows: per-trial planner − baseline (&lt; 0: planner lower, better); P = probability of "
             "improvement P(planner &lt; baseline) per paired trial.</p>")
    parts = [intro]
    is_diff = summary["baseline"].fillna("") != ""
    for (experiment, scene), part in summary.groupby(["experiment", "scene"], sort=True):
        diff = is_diff[part.index]
        content = [pivot(part[~diff], GROUP_INDEX, False, mean_cell)]
        if diff.any():
            content += ["<h4>Paired differences</h4>", pivot(part[diff], PAIR_INDEX, True, paired_cell)]
        robust = [pivot(part[~diff], GROUP_INDEX, False, robust_cell)]
        if diff.any():
            robust.append(pivot(part[diff], PAIR_INDEX, True, robust_cell))
        content.append(group(f"Robust: interquartile mean [stratified bootstrap {level:.0%} CI]", "".join(robust),
                             open_=False))
        parts.append(group(f"{experiment} · {scene}", "\n".join(content)))
    return "\n".join(parts)


SAFETY_HEADS = {"trials": "trials", "fallbacks": "fallbacks", "fallback_trials": "trials with fallbacks",
                "min_clearance_m": "min clearance [m]", "median_trial_min_m": "median of trial minima [m]"}
"""The safety table's number columns and their headings."""


def safety_html(safety: pd.DataFrame, names: Sequence[str] = ("min_clearance_m", "median_trial_min_m")) -> str:
    """The safety table (report.safety_table): clearances in m by the number rule, counts as integers; a settings
    label column only where some group has one."""
    out = safety.copy()
    if "config" in out and not (out["config"].fillna("").astype(str) != "").any():
        out = out.drop(columns="config")
    for col in out.columns:
        if col in ("trials", "fallbacks", "fallback_trials"):
            out[col] = [MISSING if not np.isfinite(v) else str(int(v)) for v in out[col].astype(float)]
        elif col in names:
            out[col] = [format_number(v) for v in out[col]]
    out = out.rename(columns=SAFETY_HEADS)
    return table(out, "safety", numeric=[SAFETY_HEADS[c] for c in safety.columns if c in SAFETY_HEADS])
