"""One-page sweep report a reviewer can print: `ipp report RESULTS_DIR --out DIR` writes DIR/index.html.

In order: the failed trials, skipped files and provenance warnings (a red box; green when there is none); the
exact commands that reproduce the folder (the recorded commit, the sweep command lines the trials recorded:
:mod:`analysis.report_run`); the claims with coloured verdicts (`analysis.claims`); a static PNG per scene of one
trial — mesh, flown path, map (:mod:`analysis.report_scene`); the summary (`analysis.stats.summary_table`: mean ±
t CI, paired differences, robust statistics); interactive Tr(P) / RMSE curves with their confidence bands and the
paired differences of every pair of planners over time (plotly); fallbacks and minimum clearance; a link to the
viewer (`analysis.view`) of trial 0 of every group; the run's metadata. Groups are collapsible (<details>);
every number follows the rule of :mod:`analysis.numbers`; one stylesheet (``report.css``, inlined) with a print
layout.

Offline and self-contained as one folder: DIR holds index.html, the scene PNGs, one viewer-*.html per group and a
single plotly.min.js they all load (copy the folder anywhere; no network needed).
"""

from __future__ import annotations

import html
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.offline import get_plotlyjs
from plotly.subplots import make_subplots

from . import arms, claims, cli, figures, load, report_run, report_scene, stats, view
from . import report_tables as tables

PLOTLY_JS = "plotly.min.js"
PALETTE = ["31,119,180", "255,127,14", "44,160,44", "214,39,40", "148,103,189", "140,86,75", "227,119,194",
           "127,127,127", "188,189,34", "23,190,207"]
"""matplotlib's C0..C9 as RGB: an arm has the same colour here as in the PNG figures (:mod:`analysis.arms`)."""
DASHES = ["solid", "dash", "dot", "dashdot"]  # curves of one planner/prior with different settings (figures'
#                                               LINESTYLES)
DIFF_STEP = 5.0  # s between the times of the paired-difference curves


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


def safety_table(records: pd.DataFrame) -> pd.DataFrame:
    """Per group: trials, fallbacks (`stats.fallback_counts`) and the minimum clearance (m) over its trials, with
    the median of the per-trial minima."""
    trials = records.groupby([*load.GROUP, "stem"], sort=True)["clearance"].min().rename("min_clearance")
    per_group = trials.groupby(load.GROUP).agg(trials="count", min_clearance_m="min", median_trial_min_m="median")
    out = per_group.reset_index()
    if "fallbacks" in records:
        out = out.merge(stats.fallback_counts(records), on=load.GROUP, how="left")
    return out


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


CSS = "report.css"
"""The report's one stylesheet (package data next to this module), inlined: index.html reads and prints alone."""
OPEN_TO_PRINT = ("<script>addEventListener('beforeprint', () => document.querySelectorAll('details')"
                 ".forEach(d => { d.open = true; }));</script>")
"""Printing opens every collapsed group: paper has no click."""


def stylesheet() -> str:
    return (resources.files(__package__) / CSS).read_text(encoding="utf-8")


def curve_groups(records: pd.DataFrame, level: float, reference: str | None,
                 baselines: Sequence[str] | None) -> str:
    """One open group per comparison (by planner, by prior: `figures.comparison_groups`): its curves and, by
    planner, the paired differences."""
    bands = stats.band(stats.resample(records), level=level)
    parts = []
    for by in ("planner", "prior"):
        for key, values in figures.comparison_groups(records, by):
            mask = np.logical_and.reduce([bands[c] == v for c, v in key.items()]) & bands[by].isin(values)
            title = f"by {by}: " + " · ".join(str(v) for v in key.values())
            plots = [curve_figure(bands[mask], title, by)]
            rivals = None if baselines is None else [b for b in baselines if b in values]
            if by == "planner" and (reference is None or reference in values) and rivals != []:
                diff = difference_figure(records, key, reference, rivals, level)
                plots += [diff] if diff is not None else []
            html_ = "\n".join(p.to_html(full_html=False, include_plotlyjs=False) for p in plots)
            parts.append(tables.group(title, f'<div class="plots">{html_}</div>', count=", ".join(values)))
    return (f"<p>Mean and {level:.0%} Student-t band per group; zoom and hover (the static pictures are under "
            "Scenes).</p>" + "\n".join(parts))


def viewer_links(results_dir: Path, records: pd.DataFrame, out: Path) -> str:
    links = "".join(f"<li>{html.escape(' · '.join(str(v) for v in g.values() if v))}: "
                    + (f'<a href="{name}">{note}</a>' if name else html.escape(note)) + "</li>"
                    for g, name, note in viewers(results_dir, records, out))
    return ("<p>Interactive 3D viewer of trial 0 of each group (the map image by image; needs WebGL).</p>"
            f"<ul>{links}</ul>")


def warning_lines(notes: Sequence[str]) -> str:
    return "".join(f'<p class="warning"><b>warning:</b> {html.escape(note)}</p>' for note in notes)


def page(title: str, subtitle: str, sections: Sequence[tuple[str, str]]) -> str:
    """The HTML document: the stylesheet inlined, plotly.js from the folder, a table of contents."""
    nav = "".join(f'<a href="#{figures.slug(name).lower()}">{html.escape(name)}</a>' for name, _ in sections)
    body = "\n".join(f'<h2 id="{figures.slug(name).lower()}">{html.escape(name)}</h2>\n{content}'
                     for name, content in sections)
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1"><title>{html.escape(title)}'
            f'</title><style>{stylesheet()}</style><script src="{PLOTLY_JS}"></script>{OPEN_TO_PRINT}</head>'
            f'<body><h1>{html.escape(title)}</h1><p class="subtitle">{html.escape(subtitle)}</p><nav>{nav}</nav>'
            f"{body}</body></html>")


def build(results_dir: str | Path, out: str | Path, times: Sequence[float] = stats.DEFAULT_TIMES,
          level: float = 0.95, reference: str | None = None, baselines: Sequence[str] | None = None) -> Path:
    """Write the report folder; returns the index.html path. Every pair of planners is compared (summary, claims,
    difference curves) unless ``reference`` / ``baselines`` restrict the summary's and the curves' pairs.

    Order: what went wrong (failed, skipped, warnings), how to reproduce, the claims, the scenes, the summary, the
    curves, safety, the viewers, the run's metadata."""
    results_dir, out = Path(results_dir), Path(out)
    records = load.load_results(results_dir)
    meta = load.load_metadata(results_dir)
    out.mkdir(parents=True, exist_ok=True)
    view.write_text(out / PLOTLY_JS, get_plotlyjs())
    summary = stats.summary_table(records, times, level, reference, baselines)
    claim_table, undefined = claims.evaluate(records, times, level)
    notes = load.notes(records)
    sections = [
        ("Failed and skipped files", report_run.problems_html(results_dir, records, len(meta))),
        ("Reproduce", report_run.reproduce_html(results_dir, meta, out, records)),
        ("Claims", warning_lines(notes) + tables.claims_html(claim_table, undefined)),
        ("Scenes", report_scene.scenes_html(report_scene.write_scene_pictures(results_dir, records, out))),
        ("Summary", warning_lines(notes) + tables.summary_html(summary, level)),
        ("Curves", curve_groups(records, level, reference, baselines)),
        ("Fallbacks and minimum clearance", tables.safety_html(safety_table(records))),
        ("Trial viewers", viewer_links(results_dir, records, out)),
        ("Run", report_run.metadata_html(results_dir, records, meta)),
    ]
    subtitle = (f"{results_dir} · {records['stem'].nunique()} trials loaded · numbers: a mean to three significant "
                "digits, its interval at the same decimal place (analysis.numbers)")
    index = out / "index.html"
    view.write_text(index, page(f"Sweep report: {results_dir.name}", subtitle, sections))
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
