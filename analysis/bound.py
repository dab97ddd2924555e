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
from .settings import setting_labels, settings

FILE = "bound.json"
RATIOS_FILE = "bound_ratios.csv"  # ipp figures: :func:`ratios` at its times, read by ipp docs-results
PLANNER = "bound"
KEYS = ["experiment", "scene", "field", "prior"]
CAVEAT = ("relative to the candidate set S: planners image off S (start pose, transit, refined poses), so "
          "Tr(P) / bound can fall below 1")


def read(results_dir: str | Path, out: str | Path | None = None) -> dict | None:
    """bound.json of the folder (in ``out``, default ``RESULTS_DIR/_figures``), or None when absent."""
    path = Path(out or Path(results_dir) / "_figures") / FILE
    return json.loads(path.read_text()) if path.exists() else None


def _labels(entries: list[dict], keys_of: list[set]) -> list[dict]:
    """Per bound.json entry, per KEYS tuple its trials have, the label of the bound settings that tell it from
    the other entries of that tuple ("key=value, ...", "" when it is the only one):
    :func:`analysis.settings.setting_labels` over the entries' recorded settings, without ``trial`` (a random
    prior's per-trial bounds are one setting's)."""
    flats = [{k: v for k, v in settings({"config": e.get("settings") or {}, "not_settings": []}).items()
              if k != "trial"} for e in entries]
    labels: list[dict] = [{} for _ in entries]
    for key in set().union(*keys_of):
        members = [i for i, keys in enumerate(keys_of) if key in keys]
        distinct = sorted({json.dumps(flats[i], sort_keys=True) for i in members})
        named = dict(zip(distinct, setting_labels([json.loads(d) for d in distinct]), strict=True))
        for i in members:
            labels[i][key] = named[json.dumps(flats[i], sort_keys=True)]
    return labels


def per_trial(data: dict | None, records: pd.DataFrame) -> pd.DataFrame:
    """The bound of each trial: stem, entry (its bound.json entry), KEYS, setting (:func:`_labels`), candidates,
    t, n, bound, gap, converged, greedy (Tr(P) of the greedy n images from S, an achievable value: NaN in files
    without it); one row per (trial of the records, candidate set, t). A trial is joined to the entry that lists
    its stem, never by its choices alone: two configurations under one prior, or a random prior's per-trial
    bounds, each keep their own."""
    columns = ["stem", "entry", *KEYS, "setting", "candidates", "t", "n", "bound", "gap", "converged", "greedy"]
    entries = (data or {}).get("groups", [])
    trials = records.drop_duplicates("stem").set_index("stem")[KEYS] if len(records) else pd.DataFrame()
    stems = [[s for s in e["stems"] if s in trials.index] for e in entries]
    keys_of = [{tuple(trials.loc[s]) for s in group} for group in stems]
    labels = _labels(entries, keys_of)
    rows = []
    for i, (entry, group) in enumerate(zip(entries, stems, strict=True)):
        for stem in group:
            key = tuple(trials.loc[stem])
            head = {"stem": stem, "entry": i, **dict(zip(KEYS, key, strict=True)), "setting": labels[i][key]}
            rows += [{**head, "candidates": s["candidates"], "t": float(r["t"]), "n": int(r["n"]),
                      "bound": float(r["bound"]), "gap": float(r["gap"]), "converged": bool(r["converged"]),
                      "greedy": float(r.get("greedy", np.nan))}
                     for s in entry.get("sets", []) for r in s["times"]]
    return pd.DataFrame(rows, columns=columns)


def table(trials: pd.DataFrame) -> pd.DataFrame:
    """The bound per (KEYS, setting, candidate set, t) of :func:`per_trial`'s rows: bound and greedy the mean over
    its entries (one entry, or one per trial for a random prior), gap the largest, converged all; ``entries``
    counts them."""
    columns = [*KEYS, "setting", "candidates", "t", "n", "bound", "gap", "converged", "greedy", "entries"]
    if trials.empty:
        return pd.DataFrame(columns=columns)
    one = trials.drop_duplicates(["entry", *KEYS, "candidates", "t"])
    out = one.groupby([*KEYS, "setting", "candidates", "t"], sort=True, dropna=False).agg(
        n=("n", "first"), bound=("bound", "mean"), gap=("gap", "max"), converged=("converged", "all"),
        greedy=("greedy", "mean"), entries=("entry", "nunique")).reset_index()
    return out.reindex(columns=columns)


def _name(row) -> str:
    """A bound's name in summary.csv's config and the legend: the candidate set, its setting, and how many
    per-trial bounds its value is the mean of."""
    mean = f"mean of {row['entries']} trials' bounds" if row["entries"] > 1 else ""
    detail = "; ".join(x for x in (row["setting"], mean) if x)
    return f"{row['candidates']} [{detail}]" if detail else row["candidates"]


def summary_rows(bounds: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """Rows of summary.csv (``columns``) from :func:`table`: planner ``bound``, config = :func:`_name`, metric
    trace, stat value, mean = the bound, n = 0 (computed, not trials: the folder's trial count, which ``ipp
    docs-results`` checks against its trial files, stays the sum of n)."""
    if bounds.empty:
        return pd.DataFrame(columns=columns)
    rows = bounds.assign(planner=PLANNER, config=bounds.apply(_name, axis=1), baseline="", baseline_config="",
                         metric="trace", stat="value", mean=bounds["bound"], n=0, half=np.nan, std=np.nan)
    return rows.reindex(columns=columns)


def ratios(trials: pd.DataFrame, records: pd.DataFrame, times: Iterable[float]) -> pd.DataFrame:
    """Each planner group's Tr(P) at t against its own trials' bounds (:func:`per_trial`): GROUP + candidates, t,
    trace (the group's mean), bound (the mean of its trials' bounds), ratio (the mean over its trials of Tr(P) /
    that trial's bound), greedy; times where the folder has a bound only. A group whose trials hold bounds of
    several settings is refused (its trials share every setting but the seed and trial, so it would be a bug), and
    so is one only some of whose trials have a bound (bound.json older than the trials); a group with none is left
    out."""
    columns = [*GROUP, "candidates", "t", "trace", "bound", "ratio", "greedy"]
    if trials.empty:
        return pd.DataFrame(columns=columns)
    values = stats.trial_values(records, [t for t in times if t in set(trials["t"])], ["trace"])
    values = values[values["stat"] == "value"][[*GROUP, "stem", "t", "value"]]
    merged = values.merge(trials[["stem", "setting", "candidates", "t", "bound", "greedy"]], on=["stem", "t"])
    spans = merged.groupby(GROUP, sort=True, dropna=False)["setting"].nunique()
    if (spans > 1).any():
        raise ValueError(f"bound: the trials of group {spans[spans > 1].index[0]} hold bounds of "
                         f"{int(spans.max())} settings, expected one")
    bounded = merged.groupby(GROUP, sort=True, dropna=False)["stem"].nunique()
    total = values.groupby(GROUP, sort=True, dropna=False)["stem"].nunique().reindex(bounded.index)
    if (bounded < total).any():  # a mean over the bounded subset would pass for the group's
        key = bounded[bounded < total].index[0]
        raise ValueError(f"bound: bound.json covers {int(bounded[key])} of the {int(total[key])} trials of group "
                         f"{key}, expected all: run ipp bound again after adding trials")
    merged = merged.assign(ratio=merged["value"] / merged["bound"])
    out = merged.groupby([*GROUP, "candidates", "t"], sort=True, dropna=False).agg(
        trace=("value", "mean"), bound=("bound", "mean"), ratio=("ratio", "mean"), greedy=("greedy", "mean"))
    return out.reset_index().reindex(columns=columns)


def write_ratios(ratio_table: pd.DataFrame, out_dir: Path) -> list[Path]:
    """``out_dir/bound_ratios.csv`` (what ``ipp docs-results`` shows of the bound) of :func:`ratios`; without a
    bound none, and an old one is removed (it would outlive a bound.json removed since)."""
    path = Path(out_dir) / RATIOS_FILE
    if ratio_table.empty:
        path.unlink(missing_ok=True)
        return []
    ratio_table.to_csv(path, index=False)
    return [path]


def markdown(ratio_table: pd.DataFrame) -> str:
    """The claims' section: one line per (group, candidate set, t), or "" when there is no bound."""
    if ratio_table.empty:
        return ""
    lines = ["", "## Tr(P) / bound (a ratio shown, not a verdict)", "",
             f"Bound: certified lower bound on Tr(P) after the n images the clock allows by t, from S (ipp bound); "
             f"{CAVEAT}. Greedy: Tr(P) of the greedy n images from S ignoring travel (achievable, not a bound): "
             "the relaxation's optimum lies between the bound and it, so a large Tr(P) / bound with Tr(P) near "
             "greedy is the relaxation's looseness, not the planner's. Each trial is divided by its own bound "
             "(a random prior's differs per trial): the ratio is the mean over the group's trials, the bound "
             "their bounds' mean.", "",
             "| experiment | scene | field | prior | planner | S | t [s] | mean Tr(P) | bound | Tr(P) / bound "
             "| greedy from S |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for _, r in ratio_table.iterrows():
        lines.append(f"| {r['experiment']} | {r['scene']} | {r['field']} | {r['prior']} | {r['planner']}"
                     f"{' [' + r['config'] + ']' if r['config'] else ''} | {r['candidates']} | {r['t']:g} | "
                     f"{r['trace']:.4g} | {r['bound']:.4g} | {r['ratio']:.3f} | {r['greedy']:.4g} |")
    return "\n".join(lines) + "\n"


def draw(fig, bounds: pd.DataFrame, key: dict) -> None:
    """Dashed line of each bound (:func:`table`; points at its times) in the Tr(P) panel (the first axis) of a
    Fig. 4 figure whose group ``key`` (experiment, scene, field, prior) has one: one line per candidate set and
    setting."""
    if bounds.empty:
        return
    mask = np.logical_and.reduce([bounds[c] == key[c] for c in KEYS if c in key])
    ax = fig.axes[0]
    for k, ((name, setting), part) in enumerate(bounds[mask].groupby(["candidates", "setting"], sort=True)):
        part = part.sort_values("t")
        label = f"bound, S = {name.split(' (')[0]}" + (f" [{setting}]" if setting else "")
        ax.plot(part["t"], part["bound"], linestyle="--", marker="o", markersize=2, linewidth=0.8,
                color=("black", "dimgray", "gray")[k % 3], label=label)
    if mask.any():
        ax.legend(handles=[h for h in ax.get_lines() if h.get_label().startswith("bound")], fontsize=4,
                  loc="upper right", frameon=False, title="relative to S (can be > Tr(P))", title_fontsize=4)
