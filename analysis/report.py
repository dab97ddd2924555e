"""One-page sweep report: `python -m analysis.report RESULTS_DIR --out DIR` writes DIR/index.html.

The page holds: the run's metadata (trials, host, wall time, code and package versions, the settings that differ
between groups), the summary table (`analysis.stats.summary_table`: mean ± t CI, and the robust statistics:
interquartile mean, stratified bootstrap CI, probability of improvement), the claims report
(`analysis.claims`), interactive Tr(P) / RMSE curves with their confidence bands per group and the paired
differences of every pair of planners over time (plotly), fallbacks and minimum clearance per planner, the failed
trials with their errors (`_failed/*.json`), and a link to the viewer (`analysis.view`) of trial 0 of every group.

Offline and self-contained as one folder: DIR holds index.html, one viewer-*.html per group and a single
plotly.min.js they all load (copy the folder anywhere; no network needed).
"""

from __future__ import annotations

import html
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from . import arms, claims, cli, figures, load, stats, view

PLOTLY_JS = "plotly.min.js"
PALETTE = ["31,119,180", "255,127,14", "44,160,44", "214,39,40", "148,103,189", "140,86,75", "227,119,194",
           "127,127,127", "188,189,34", "23,190,207"]
"""matplotlib's C0..C9 as RGB: an arm has the same colour here as in the PNG figures (:mod:`analysis.arms`)."""
DASHES = ["solid", "dash", "dot", "dashdot"]  # curves of one planner/prior with different settings (figures'
#                                               LINESTYLES)
DIFF_STEP = 5.0  # s between the times of the paired-difference curves


# --- markdown tables (analysis.stats / analysis.claims write them) as HTML ------------------------------------


def markdown_html(text: str) -> str:
    """The subset of markdown that summary_markdown / claims.markdown write: ### headings, pipe tables, lines."""
    out, table = [], []

    def flush():
        if table:
            rows = [[html.escape(c.strip()) for c in line.strip().strip("|").split("|")] for line in table
                    if not re.fullmatch(r"\|?(\s*:?-+:?\s*\|)+\s*:?-*:?\s*", line.strip())]
            head, body = rows[0], rows[1:]
            out.append("<table><thead><tr>" + "".join(f"<th>{c}</th>" for c in head) + "</tr></thead><tbody>"
                       + "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in body)
                       + "</tbody></table>")
            table.clear()

    for line in text.splitlines():
        if line.lstrip().startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("#"):
            level = min(6, len(line) - len(line.lstrip("#")) + 1)
            out.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line.strip().startswith("```"):
            continue
        elif line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "\n".join(out)


# --- interactive curves ---------------------------------------------------------------------------------------


def _rgb(index: int) -> str:
    return PALETTE[index % len(PALETTE)]


def _band_traces(fig, b: pd.DataFrame, name: str, color: str, row: int, col: int, legend: bool,
                 dash: str = "solid") -> None:
    """Mean step line and its CI band (a filled polygon) of one curve."""
    b = b.sort_values("t")
    line = {"color": f"rgb({color})", "shape": "hv", "dash": dash}
    fig.add_trace(go.Scatter(x=b["t"], y=b["mean"], mode="lines", line=line,
                             name=name, legendgroup=name, showlegend=legend), row=row, col=col)
    ok = b["half"].notna()
    if ok.any():
        t = b.loc[ok, "t"].to_numpy()
        fig.add_trace(go.Scatter(x=np.concatenate([t, t[::-1]]),
                                 y=np.concatenate([b.loc[ok, "hi"], b.loc[ok, "lo"][::-1]]),
                                 fill="toself", fillcolor=f"rgba({color},0.2)", line={"width": 0, "shape": "hv"},
                                 hoverinfo="skip", name=f"{name} band", legendgroup=name, showlegend=False),
                      row=row, col=col)


def curve_figure(bands: pd.DataFrame, title: str, by: str = "planner") -> go.Figure:
    """Tr(P) and RMSE vs time, one curve (mean ± CI band) per value of `by` and settings label: an arm's colour
    (:func:`analysis.arms.color_index`, as in the PNG figures), one line dash per settings label."""
    fig = make_subplots(rows=1, cols=2, subplot_titles=[figures.AXIS_LABELS[m] for m in stats.METRICS])
    names = arms.order(bands[by], by)
    for name in names:
        configs = sorted(bands.loc[bands[by] == name, "config"].unique())
        for index, config in enumerate(configs):
            label = figures.LABELS.get(name, name) + (f" [{config}]" if config else "")
            for col, metric in enumerate(stats.METRICS, start=1):
                b = bands[(bands[by] == name) & (bands["config"] == config) & (bands["metric"] == metric)]
                n = int(b["n"].max()) if len(b) else 0
                _band_traces(fig, b, f"{label} (n={n})", _rgb(arms.color_index(name, names, by)), 1, col,
                             legend=col == 1, dash=DASHES[index % len(DASHES)])
        fig.update_xaxes(title_text="time [s]")
    fig.update_layout(title=title, height=380, margin={"t": 60, "b": 40, "l": 50, "r": 20})
    return fig


def difference_figure(records: pd.DataFrame, key: dict, reference: str | None = None,
                      baselines: Sequence[str] | None = None, level: float = 0.95) -> go.Figure | None:
    """Paired differences a − b of planners (per trial, `stats.paired_differences`: every pair, the earlier in
    :func:`analysis.arms.order` first, unless ``reference`` / ``baselines`` restrict them) every DIFF_STEP s, mean ±
    CI band; None when no pair exists."""
    sub = records[np.logical_and.reduce([records[c] == v for c, v in key.items()])]
    horizon = max(stats.horizons(sub).values())
    values = stats.trial_values(sub, stats.time_grid(horizon, DIFF_STEP))
    diffs = stats.paired_differences(values[values["stat"] == "value"], reference, baselines, level)
    if not len(diffs):
        return None
    diffs = diffs.assign(lo=diffs["mean"] - diffs["half"], hi=diffs["mean"] + diffs["half"])
    fig = make_subplots(rows=1, cols=2, subplot_titles=[f"Δ{figures.AXIS_LABELS[m]}" for m in stats.METRICS])
    pairs = diffs[["planner", "config", "baseline", "baseline_config"]].drop_duplicates()
    pairs = sorted(pairs.itertuples(index=False), key=lambda p: (arms.rank(p[0], "planner"), p[1],
                                                                  arms.rank(p[2], "planner"), p[3]))
    for index, (mine, config, baseline, baseline_config) in enumerate(pairs):
        label = f"{mine}{f' [{config}]' if config else ''} − {baseline}" + \
            (f" [{baseline_config}]" if baseline_config else "")
        for col, metric in enumerate(stats.METRICS, start=1):
            b = diffs[(diffs["planner"] == mine) & (diffs["config"] == config) & (diffs["baseline"] == baseline)
                      & (diffs["baseline_config"] == baseline_config) & (diffs["metric"] == metric)]
            _band_traces(fig, b, f"{label} (n={int(b['n'].max())})", _rgb(index + 1), 1, col, legend=col == 1)
    for col in (1, 2):
        fig.add_hline(y=0, line={"color": "grey", "width": 1}, row=1, col=col)
    fig.update_xaxes(title_text="time [s]")
    fig.update_layout(title=f"paired per trial (seed, trial), {level:.0%} t band; a − b < 0: a lower (better)",
                      height=360, margin={"t": 60, "b": 40, "l": 50, "r": 20})
    return fig


# --- tables ---------------------------------------------------------------------------------------------------


def _table(df: pd.DataFrame) -> str:
    return df.to_html(index=False, escape=True, border=0, na_rep="–", float_format=lambda x: f"{x:.4g}")


def safety_table(records: pd.DataFrame) -> pd.DataFrame:
    """Per group: trials, fallbacks (`stats.fallback_counts`) and the minimum clearance (m) over its trials, with
    the median of the per-trial minima."""
    trials = records.groupby([*load.GROUP, "stem"], sort=True)["clearance"].min().rename("min_clearance")
    per_group = trials.groupby(load.GROUP).agg(trials="count", min_clearance_m="min", median_trial_min_m="median")
    out = per_group.reset_index()
    if "fallbacks" in records:
        out = out.merge(stats.fallback_counts(records), on=load.GROUP, how="left")
    return out


CHOICE_NODES = ("experiment_name", "scene.", "field.", "prior.", "planner.", "options.")
"""Settings that follow from the config-group choices (a planner's own keys): the group columns show those."""


def differing_settings(meta: pd.DataFrame) -> pd.DataFrame:
    """The settings (`load.settings`, dotted keys) whose value differs between the trials, beyond those that
    follow from the config-group choices (:data:`CHOICE_NODES`), with their values."""
    flats = [load.settings(m) for m in meta["meta"]]
    keys = sorted({k for f in flats for k in f if not k.startswith(CHOICE_NODES)})
    rows = []
    for key in keys:
        values = sorted({f.get(key, "(unset)") for f in flats})
        if len(values) > 1:
            rows.append({"setting": key, "values": ", ".join(v[:60] for v in values[:8])})
    return pd.DataFrame(rows, columns=["setting", "values"])


def sweep_runs(results_dir: Path) -> pd.DataFrame:
    """The sweeps that wrote into results_dir (their `_hydra/*/progress.json`): host, start, wall time, trials."""
    rows = []
    for state in sorted((results_dir / "_hydra").glob("*/progress.json")):
        try:
            s = json.loads(state.read_text())
        except (OSError, ValueError):
            continue
        wall = s.get("finished", np.nan) - s.get("started", np.nan) if "finished" in s else np.nan
        rows.append({"sweep": state.parent.name, "host": s.get("host", "not recorded"), "trials": s.get("total"),
                     "wall_min": wall / 60, "one_off_s": s.get("one_off_s", np.nan)})
    return pd.DataFrame(rows, columns=["sweep", "host", "trials", "wall_min", "one_off_s"])


def metadata_section(results_dir: Path, records: pd.DataFrame) -> str:
    meta = load.load_metadata(results_dir)
    def short(column: str, missing: str) -> pd.Series:  # an all-missing column reads as float NaN: no str fill
        return meta[column].map(lambda v: str(v)[:12] if isinstance(v, str) else missing).value_counts()

    versions, shas = short("code_version", load.UNKNOWN_VERSION), short("git_sha", "unknown")
    packages = meta["meta"].iloc[0].get("versions", {}) if len(meta) else {}
    wall = meta["wall_s"].astype(float)
    labels = records.drop_duplicates(load.GROUP)[load.GROUP].rename(columns={"config": "settings label"})
    parts = [f"<p>{len(meta)} trial files, {records['stem'].nunique()} loaded; trial wall time: total "
             f"{wall.sum() / 60:.1f} min (CPU-serial), median {wall.median():.1f} s, max {wall.max():.1f} s.</p>",
             "<h3>Sweeps</h3>", _table(sweep_runs(results_dir)),
             "<h3>Code versions</h3><p>ipp source hash: " + ", ".join(f"{k} ({v} trials)" for k, v in
                                                                      versions.items())
             + "; git: " + ", ".join(f"{k} ({v})" for k, v in shas.items()) + "</p>",
             "<p>packages: " + html.escape(", ".join(f"{k} {v}" for k, v in packages.items())) + "</p>",
             "<h3>Groups and the settings that differ</h3><p>Groups (the loader's settings label, `analysis.load`); "
             "then the settings that differ between trials beyond the config-group choices (none: one setting).</p>",
             _table(labels), _table(differing_settings(meta))]
    return "\n".join(parts)


def failed_section(results_dir: Path) -> str:
    failed = load.failed_trials(results_dir)
    if not failed:
        return "<p>No failed trials (<code>_failed/</code> is empty).</p>"
    items = [f"<details><summary><b>{html.escape(f['stem'])}</b>: {html.escape(str(f.get('error', '?')))}"
             f"</summary><pre>{html.escape(str(f.get('traceback', ''))[-4000:])}</pre></details>" for f in failed]
    return f"<p>{len(failed)} failed trial(s), not in the statistics:</p>" + "\n".join(items)


# --- the page -------------------------------------------------------------------------------------------------


def viewers(results_dir: Path, records: pd.DataFrame, out: Path) -> list[tuple[dict, str, str]]:
    """A viewer per group for its lowest trial index (trial 0): [(group, file name or "", note)]."""
    done = []
    firsts = records.sort_values(["trial", "seed"]).drop_duplicates(load.GROUP)
    for _, r in firsts.sort_values(load.GROUP).iterrows():
        group = {c: r[c] for c in load.GROUP}
        name = "viewer-" + figures.slug("-".join(str(r[c]) for c in load.CHOICES + ["config"] if r[c])) + \
            f"-trial{int(r['trial'])}.html"
        try:
            view.write_viewer(results_dir, r["stem"], out / name, plotlyjs="directory")
            done.append((group, name, f"trial {int(r['trial'])}"))
        except view.ViewError as err:
            done.append((group, "", str(err)))
    return done


STYLE = """body{font-family:sans-serif;margin:1em 2em;max-width:1400px} table{border-collapse:collapse;
font-size:0.85em;margin:0.5em 0} th,td{border:1px solid #ccc;padding:2px 6px;text-align:left} th{background:#eee}
h2{border-bottom:2px solid #ddd;margin-top:1.5em} .warning{background:#fff3cd;padding:2px 6px}
pre{font-size:0.8em;background:#f6f6f6;padding:0.5em}"""


def build(results_dir: str | Path, out: str | Path, times: Sequence[float] = stats.DEFAULT_TIMES,
          level: float = 0.95, reference: str | None = None, baselines: Sequence[str] | None = None) -> Path:
    """Write the report folder; returns the index.html path. Every pair of planners is compared (summary, claims,
    difference curves) unless ``reference`` / ``baselines`` restrict the summary's and the curves' pairs."""
    results_dir, out = Path(results_dir), Path(out)
    records = load.load_results(results_dir)
    out.mkdir(parents=True, exist_ok=True)
    view.write_text(out / PLOTLY_JS, get_plotlyjs())
    summary = stats.summary_table(records, times, level, reference, baselines)
    table, undefined = claims.evaluate(records, times, level)
    bands = stats.band(stats.resample(records), level=level)
    plots = []
    for by in ("planner", "prior"):
        for key, values in figures.comparison_groups(records, by):
            mask = np.logical_and.reduce([bands[c] == v for c, v in key.items()]) & bands[by].isin(values)
            title = f"by {by}: " + " · ".join(str(v) for v in key.values())
            plots.append(curve_figure(bands[mask], title, by))
            rivals = None if baselines is None else [b for b in baselines if b in values]
            if by == "planner" and (reference is None or reference in values) and rivals != []:
                diff = difference_figure(records, key, reference, rivals, level)
                if diff is not None:
                    plots.append(diff)
    curves = "\n".join(p.to_html(full_html=False, include_plotlyjs=False) for p in plots)
    links = "".join(f"<li>{html.escape(' · '.join(str(v) for v in g.values() if v))}: "
                    + (f'<a href="{name}">{note}</a>' if name else html.escape(note)) + "</li>"
                    for g, name, note in viewers(results_dir, records, out))
    notes = load.notes(records)
    warnings = "".join(f'<p class="warning"><b>warning:</b> {html.escape(note)}</p>' for note in notes)
    sections = [
        ("Run", warnings + metadata_section(results_dir, records)),
        ("Summary", markdown_html(stats.summary_markdown(summary, notes))),
        ("Claims", markdown_html(claims.markdown(table, undefined, notes))),
        ("Curves", f"<p>Mean and {level:.0%} Student-t band per group; zoom and hover.</p>{curves}"),
        ("Fallbacks and minimum clearance", _table(safety_table(records))),
        ("Failed trials", failed_section(results_dir)),
        ("Trial viewers", f"<ul>{links}</ul>"),
    ]
    body = "\n".join(f'<h2 id="{figures.slug(name).lower()}">{name}</h2>\n{content}' for name, content in sections)
    page = (f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Sweep report: '
            f'{html.escape(results_dir.name)}</title><style>{STYLE}</style>'
            f'<script src="{PLOTLY_JS}"></script></head><body><h1>Sweep report: {html.escape(str(results_dir))}</h1>'
            f"{body}</body></html>")
    index = out / "index.html"
    view.write_text(index, page)
    return index


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: 0 when it wrote the report, 2 with one line on bad input."""
    p = cli.Parser(prog=cli.prog("report"), description=__doc__.splitlines()[0])
    p.add_argument("results_dir", type=Path)
    p.add_argument("--out", type=Path, required=True, help="report folder (index.html, viewers, plotly.min.js)")
    p.add_argument("--times", type=float, nargs="+", default=list(stats.DEFAULT_TIMES))
    p.add_argument("--level", type=float, default=0.95)
    args = p.parse_args(argv)
    claims.check_level(args.level)
    index = build(args.results_dir, args.out, args.times, args.level)
    size = sum(f.stat().st_size for f in args.out.iterdir() if f.is_file())
    print(f"wrote {index} ({len(list(args.out.glob('viewer-*.html')))} viewers; folder {size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
