"""The certified lower bound on Tr(P) in the outputs of a results folder (issue 28, item 3).

``ipp bound RESULTS_DIR`` (:mod:`ipp.bound`) writes ``RESULTS_DIR/_figures/bound.json``: per group of the folder's
trials (the trials' stems) and per candidate set S, the bound at each time t for the n images the clock allows by
t. When the file is there, ``ipp figures`` draws it as a dashed line in the Tr(P) panel of Fig. 4, summary.csv gets
rows with planner ``bound`` (config = the candidate set, mean = the bound, n = 0), and claims.md a section of each
planner's mean Tr(P) / bound at the requested times: a ratio shown, not a verdict. Planners image off S (the
start pose, images in transit, refined poses), so the ratio is relative to S and can fall below 1. Without the
file every output is as before.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from . import stats
from .load import GROUP

FILE = "bound.json"
PLANNER = "bound"
KEYS = ["experiment", "scene", "field", "prior"]
CAVEAT = ("relative to the candidate set S: planners image off S (start pose, transit, refined poses), so "
          "Tr(P) / bound can fall below 1")


def read(results_dir: str | Path, out: str | Path | None = None) -> dict | None:
    """bound.json of the folder (in ``out``, default ``RESULTS_DIR/_figures``), or None when absent."""
    path = Path(out or Path(results_dir) / "_figures") / FILE
    return json.loads(path.read_text()) if path.exists() else None


def table(data: dict | None, records: pd.DataFrame) -> pd.DataFrame:
    """Tidy bounds: KEYS + candidates, t, n, bound, gap, converged, greedy (Tr(P) of the greedy n images from S,
    an achievable value: NaN in files without it); one row per (records' group without the
    planner, candidate set, t). The groups are the records' of the stems each bound.json entry covers."""
    columns = [*KEYS, "candidates", "t", "n", "bound", "gap", "converged", "greedy"]
    rows = []
    for entry in (data or {}).get("groups", []):
        keys = records.loc[records["stem"].isin(entry["stems"]), KEYS].drop_duplicates()
        for _, key in keys.iterrows():
            for candidate_set in entry.get("sets", []):
                rows += [{**key.to_dict(), "candidates": candidate_set["candidates"], "t": float(r["t"]),
                          "n": int(r["n"]), "bound": float(r["bound"]), "gap": float(r["gap"]),
                          "converged": bool(r["converged"]), "greedy": float(r.get("greedy", np.nan))}
                         for r in candidate_set["times"]]
    return pd.DataFrame(rows, columns=columns)


def summary_rows(bounds: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """Rows of summary.csv (``columns``) with planner ``bound``: config = the candidate set, metric trace, stat
    value, mean = the bound, n = 0 (computed, not trials: the folder's trial count, which ``ipp docs-results``
    checks against its trial files, stays the sum of n)."""
    if bounds.empty:
        return pd.DataFrame(columns=columns)
    rows = bounds.assign(planner=PLANNER, config=bounds["candidates"], baseline="", baseline_config="",
                         metric="trace", stat="value", mean=bounds["bound"], n=0, half=np.nan, std=np.nan)
    return rows.reindex(columns=columns)


def ratios(bounds: pd.DataFrame, records: pd.DataFrame, times: Iterable[float]) -> pd.DataFrame:
    """Each planner group's mean Tr(P) at t over its trials, divided by the bound at t: GROUP + candidates, t,
    trace, bound, ratio, greedy (times where the folder has a bound only)."""
    columns = [*GROUP, "candidates", "t", "trace", "bound", "ratio", "greedy"]
    if bounds.empty:
        return pd.DataFrame(columns=columns)
    values = stats.trial_values(records, [t for t in times if t in set(bounds["t"])], ["trace"])
    values = values[values["stat"] == "value"]
    per_t = values.groupby([*GROUP, "t"], sort=True, dropna=False)["value"].mean().rename("trace").reset_index()
    merged = per_t.merge(bounds[[*KEYS, "candidates", "t", "bound", "greedy"]], on=[*KEYS, "t"])
    return merged.assign(ratio=merged["trace"] / merged["bound"]).reindex(columns=columns)


def markdown(ratio_table: pd.DataFrame) -> str:
    """The claims' section: one line per (group, candidate set, t), or "" when there is no bound."""
    if ratio_table.empty:
        return ""
    lines = ["", "## Tr(P) / bound (a ratio shown, not a verdict)", "",
             f"Bound: certified lower bound on Tr(P) after the n images the clock allows by t, from S (ipp bound); "
             f"{CAVEAT}. Greedy: Tr(P) of the greedy n images from S ignoring travel (achievable, not a bound): "
             "the relaxation's optimum lies between the bound and it, so a large Tr(P) / bound with Tr(P) near "
             "greedy is the relaxation's looseness, not the planner's.", "",
             "| experiment | scene | field | prior | planner | S | t [s] | mean Tr(P) | bound | Tr(P) / bound "
             "| greedy from S |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in ratio_table.iterrows():
        lines.append(f"| {r['experiment']} | {r['scene']} | {r['field']} | {r['prior']} | {r['planner']}"
                     f"{' [' + r['config'] + ']' if r['config'] else ''} | {r['candidates']} | {r['t']:g} | "
                     f"{r['trace']:.4g} | {r['bound']:.4g} | {r['ratio']:.3f} | {r['greedy']:.4g} |")
    return "\n".join(lines) + "\n"


def draw(fig, bounds: pd.DataFrame, key: dict) -> None:
    """Dashed line of the bound (points at its times) in the Tr(P) panel (the first axis) of a Fig. 4 figure
    whose group ``key`` (experiment, scene, field, prior) has one."""
    if bounds.empty:
        return
    mask = np.logical_and.reduce([bounds[c] == key[c] for c in KEYS if c in key])
    ax = fig.axes[0]
    for k, (name, part) in enumerate(bounds[mask].groupby("candidates", sort=True)):
        part = part.sort_values("t")
        ax.plot(part["t"], part["bound"], linestyle="--", marker="o", markersize=2, linewidth=0.8,
                color=("black", "dimgray", "gray")[k % 3], label=f"bound, S = {name.split(' (')[0]}")
    if mask.any():
        ax.legend(handles=[h for h in ax.get_lines() if h.get_label().startswith("bound")], fontsize=4,
                  loc="upper right", frameon=False, title="relative to S (can be > Tr(P))", title_fontsize=4)
