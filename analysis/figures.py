"""The paper's figures from a results dir, and the CLI `python -m analysis.figures RESULTS_DIR --out FIG_DIR`.

- Fig. 4 (and Fig. 8 for the airliner): Tr(P) and RMSE vs time, one curve per planner → fig4_<scene>_<prior>
- Fig. 6: the same per prior → fig6_<scene>_<planner>
- Fig. 5 / 7: ground truth, trajectory with viewpoints, map mean/variance at start/middle/end of one trial
  → fig5_<scene>_<planner>_trial<k>
- summary.csv / summary.md: mean ± CI at chosen times, normalised areas, paired differences, fallbacks
- claims.md / claims.json: the paper's claims with verdicts (`analysis.claims`, the same times and level)

Trials of different settings are different curves and summary rows, labelled by the settings that differ
(`analysis.load.label_configs`, e.g. "IPP [budget=60]"). Warnings (stderr, one line per group) flag groups that
mix code versions or have trials whose planner fell back; a trial repeated in one group stops with exit 2.

Figures are built as `matplotlib.figure.Figure` objects (no pyplot state), so the same functions serve the
CLI (Agg) and a notebook.
"""

from __future__ import annotations

import argparse
import io
import json
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from mpl_toolkits.mplot3d.art3d import Poly3DCollection

from . import arms, bound, claims, cli, load, stats

STYLE = {
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "legend.fontsize": 7,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "lines.linewidth": 1.2,
    "pdf.fonttype": 42,  # editable text in the PDF
}
COLUMN_WIDTH = 3.5  # in: one IEEE column
PAGE_WIDTH = 7.16  # in: both columns
DPI = 200

LABELS = {"ipp": "IPP", "mgp": "mGP", "spd": "SPD", "lbmatern": "LB-Matérn"}
"""Display names of built-in arms in legends and titles; any other arm shows its own name."""
AXIS_LABELS = {"trace": "Tr(P)", "rmse": "RMSE", "nll": "NLL"}
FIELD_CMAP, VAR_CMAP = "viridis", "plasma"
UNMAPPED = (0.82, 0.82, 0.82, 1.0)
LINESTYLES = ["-", "--", ":", "-."]  # curves of one planner/prior with different settings


def _color(name: str, names: Sequence[str], by: str) -> str:
    """The matplotlib colour of an arm (:func:`analysis.arms.color_index`): a built-in's in every figure (ipp and
    mgp are always C0), another's the next free one among the figure's ``names``."""
    return f"C{arms.color_index(name, names, by)}"


def slug(text: str) -> str:
    """A file-name-safe version of text."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "-", str(text)).strip("-") or "x"


# --- 2D curves (Fig. 4, 6, 8) -------------------------------------------------------------------------------


def plot_curves(bands: pd.DataFrame, by: str, metrics: Sequence[str] = stats.METRICS, title: str = "") -> Figure:
    """One figure with one panel per metric: mean line and shaded CI band vs time, one curve per value of `by`.

    bands: rows of `stats.band` for one figure (several values of `by`, e.g. planner; one curve per value of `by`
    and settings label `config`, if present: the same colour, another line style). Curves with a single trial
    are drawn without a band and labelled "n=1, no band". Width COLUMN_WIDTH.
    """
    bands = bands if "config" in bands else bands.assign(config="")
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(COLUMN_WIDTH, 1.75), layout="constrained")
        axes = fig.subplots(1, len(metrics), squeeze=False)[0]
        names = arms.order(bands[by], by)
        curves = [(name, config) for name in names
                  for config in sorted(bands.loc[bands[by] == name, "config"].unique())]
        for ax, metric in zip(axes, metrics, strict=True):
            for name, config in curves:
                b = bands[(bands[by] == name) & (bands["config"] == config) & (bands["metric"] == metric)]
                b = b.sort_values("t")
                style = LINESTYLES[[c for n, c in curves if n == name].index(config) % len(LINESTYLES)]
                _curve(ax, b, _label(name, b, config), _color(name, names, by), style)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(AXIS_LABELS.get(metric, metric))
            ax.set_xlim(0, bands["t"].max())
            ax.grid(alpha=0.3, linewidth=0.5)
        handles, labels = axes[0].get_legend_handles_labels()
        # Three short labels fit side by side in one column's width; settings labels make them longer.
        ncols = max(1, min(len(curves), 3, 66 // max(map(len, labels), default=1)))
        fig.legend(handles, labels, loc="outside upper center", ncols=ncols, frameon=False,
                   title=title or None, title_fontsize=6)
    return fig


def _label(name: str, b: pd.DataFrame, config: str = "") -> str:
    n = int(b["n"].max()) if len(b) else 0
    settings = f" [{config}]" if config else ""
    return f"{LABELS.get(name, name)}{settings} (n={n}{', no band' if n < 2 else ''})"


def _curve(ax, b: pd.DataFrame, label: str, color: str, style: str = "-") -> None:
    """Mean as a step curve (the metrics are piecewise constant between images) plus its band where defined."""
    ax.step(b["t"], b["mean"], where="post", color=color, linestyle=style, label=label)
    if b["half"].notna().any():
        ax.fill_between(b["t"], b["lo"], b["hi"], step="post", color=color, alpha=0.25, linewidth=0)


def comparison_groups(records: pd.DataFrame, by: str) -> list[tuple[dict, list[str]]]:
    """Figure groups: each (experiment, scene, field, <the other of planner/prior>) with >= 2 values of `by`;
    for `by="planner"` also a scene flown with a single planner and prior (the airliner's Fig. 8).

    Returns [(key dict, values of `by`)], sorted.
    """
    fixed = [c for c in load.CHOICES if c != by]
    out = []
    for key, g in records.groupby(fixed, sort=True):
        values = arms.order(g[by].unique(), by)
        scene = records[(records["experiment"] == g["experiment"].iloc[0]) & (records["scene"] == g["scene"].iloc[0])]
        alone = by == "planner" and scene[["planner", "prior"]].drop_duplicates().shape[0] == 1
        if len(values) >= 2 or alone:
            out.append((dict(zip(fixed, key, strict=True)), values))
    return out


def figure_names(keys: Sequence[dict], prefix: str, parts: Sequence[str]) -> list[str]:
    """File stems prefix_<part>_<part>…; field, then experiment, are appended only when needed to be unique."""
    cols = list(parts)
    for extra in ("field", "experiment"):
        names = [f"{prefix}_" + "_".join(slug(k[c]) for c in cols) for k in keys]
        if len(set(names)) == len(names):
            return names
        cols.append(extra)
    return [f"{prefix}_" + "_".join(slug(k[c]) for c in cols) for k in keys]


def curve_figures(bands: pd.DataFrame, records: pd.DataFrame, by: str,
                  bounds: pd.DataFrame | None = None) -> list[tuple[str, Figure, list[str]]]:
    """Fig. 4 (by="planner", named fig4_<scene>_<prior>) or Fig. 6 (by="prior", fig6_<scene>_<planner>) figures;
    Fig. 4 with the Tr(P) bound dashed where ``bounds`` (:func:`analysis.bound.table`) has it.

    Returns [(file stem, figure, notes)].
    """
    prefix, other = ("fig4", "prior") if by == "planner" else ("fig6", "planner")
    groups = comparison_groups(records, by)
    names = figure_names([k for k, _ in groups], prefix, ["scene", other])
    out = []
    for name, (key, values) in zip(names, groups, strict=True):
        mask = np.logical_and.reduce([bands[c] == v for c, v in key.items()]) & bands[by].isin(values)
        sub = bands[mask]
        title = " · ".join(str(key[c]) for c in ("experiment", "scene", "field", other))
        per_curve = sub.groupby([by, "config"], sort=True)["n"].max()
        single = [f"{v} [{c}]" if c else v for (v, c), n in per_curve.items() if n < 2]
        notes = [f"{name}: {by} {', '.join(single)} have a single trial; no CI band drawn"] if single else []
        fig = plot_curves(sub, by, title=title)
        if by == "planner" and bounds is not None:
            bound.draw(fig, bounds, key)
        out.append((name, fig, notes))
    return out


# --- 3D maps (Fig. 5, 7) ------------------------------------------------------------------------------------


def pick_3d_trials(records: pd.DataFrame) -> pd.DataFrame:
    """One trial per (scene, planner): the lowest trial number, preferring the prior most planners of that scene
    share (the Fig. 4 comparison's). Returns rows of trial keys (one per (scene, planner))."""
    trials = records.drop_duplicates(stats.trial_keys(records))[stats.trial_keys(records)]
    picks = []
    for _, g in trials.groupby(["scene", "planner"], sort=True):
        scene = trials[trials["scene"] == g["scene"].iloc[0]]
        shared = scene.groupby("prior")["planner"].nunique()
        preferred = sorted(shared[shared == shared.max()].index)[0]
        g = g.assign(_other=(g["prior"] != preferred).astype(int))
        picks.append(g.sort_values(["_other", "trial", "experiment", "field", "prior", "seed"]).iloc[0])
    return pd.DataFrame(picks).drop(columns="_other").reset_index(drop=True)


def _limits(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 0.02 * max(float(np.max(hi - lo)), 1e-9)
    return lo - pad, hi + pad


def _setup_3d(ax, lo: np.ndarray, hi: np.ndarray, labels: bool, view: tuple[float, float]) -> None:
    """Equal aspect from the data ranges; axis labels with units only where asked (the map panels stay clean)."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    # zoom < 1 leaves room inside the panel for the tick and axis labels (the z label sits at the right edge).
    ax.set_box_aspect(tuple(np.maximum(hi - lo, 1e-9)), zoom=0.8 if labels else 1.0)
    ax.view_init(elev=view[0], azim=view[1])
    if labels:
        for setter, name in zip((ax.set_xlabel, ax.set_ylabel, ax.set_zlabel), "xyz", strict=True):
            setter(f"{name} [m]", fontsize=6, labelpad=-7)
        for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
            axis.set_major_locator(MaxNLocator(3))  # small panel: few ticks, or their labels collide
        ax.tick_params(labelsize=5, pad=-3)
    else:
        ax.set_axis_off()


LARGE_MESH = 20_000
"""Facets above which a 3D panel is drawn without edges and without antialiasing: the seams antialiasing
leaves between facets are then absent, and a panel of 100k facets renders in ~2.0 s instead of ~2.6 s
(measured at 300 dpi; 8 panels, PNG + PDF)."""


def _mesh(ax, tri: np.ndarray, colors: np.ndarray) -> Poly3DCollection:
    if len(tri) > LARGE_MESH:
        coll = Poly3DCollection(tri, facecolors=colors, edgecolors="none", antialiased=False)
    else:  # edges in the face colour hide the hairline seams antialiasing leaves between facets
        coll = Poly3DCollection(tri, facecolors=colors, edgecolors=colors, linewidths=0.2)
    coll.set_rasterized(True)  # keeps the PDF small for thousands of facets
    ax.add_collection3d(coll)
    return coll


def _colors(values: np.ndarray, mapped: np.ndarray, cmap, norm: Normalize) -> np.ndarray:
    """RGBA per facet (F, 4); unmapped or missing facets light grey."""
    rgba = cmap(norm(np.nan_to_num(values)))
    rgba[~mapped | ~np.isfinite(values)] = UNMAPPED
    return rgba


def _trajectory(ax, path: pd.DataFrame, viewpoints: pd.DataFrame, size: float) -> None:
    """Flown path, image poses (markers) and their yaw (short arrows), drawn above the mesh."""
    lines = load.broken_lines(path)
    ax.plot(lines["x"], lines["y"], lines["z"], color="k", linewidth=0.8, zorder=3)
    ax.scatter(viewpoints["x"], viewpoints["y"], viewpoints["z"], s=4, color="C3", depthshade=False, zorder=4)
    yaw = viewpoints["yaw"].to_numpy()
    ax.quiver(viewpoints["x"], viewpoints["y"], viewpoints["z"], np.cos(yaw), np.sin(yaw), np.zeros_like(yaw),
              length=size, normalize=True, color="C3", linewidth=0.5, arrow_length_ratio=0.3, zorder=4)
    starts = path.groupby("uav").first() if len(path) else viewpoints.iloc[:1]  # one per UAV of a fleet
    ax.scatter(starts["x"], starts["y"], starts["z"], s=12, marker="^", color="C2", depthshade=False, zorder=5)


def plot_3d(
    mesh: load.Mesh,
    maps: pd.DataFrame,
    times: dict[str, float],
    path: pd.DataFrame,
    viewpoints: pd.DataFrame,
    title: str = "",
    view: tuple[float, float] = (25.0, -60.0),
) -> Figure:
    """Fig. 5/7-style figure, 2 × 4 panels: ground truth (top) and trajectory (bottom) in the first column, then
    map mean (top) and variance (bottom) at start / middle / end; one colour bar per row.

    mesh: F facets; maps: per-facet table (facet, truth, mean_*, var_*); path: (P rows t, x, y, z, yaw);
    viewpoints: the image poses (x, y, z, yaw) of the trial's records. Width PAGE_WIDTH.
    """
    vals = maps.set_index("facet").reindex(mesh.facet)
    tri, mapped = mesh.triangles, mesh.mapped
    field_cmap, var_cmap = matplotlib.colormaps[FIELD_CMAP], matplotlib.colormaps[VAR_CMAP]
    stages = [s for s in ("start", "middle", "end") if f"mean_{s}" in vals]
    field_cols = ["truth", *(f"mean_{s}" for s in stages)]
    field_norm = _norm(vals, field_cols, mapped, zero=False)
    var_norm = _norm(vals, [f"var_{s}" for s in stages], mapped, zero=True)
    lo, hi = _limits(tri.reshape(-1, 3))
    plo, phi = _limits(np.vstack([tri.reshape(-1, 3), path[["x", "y", "z"]].to_numpy(),
                                  viewpoints[["x", "y", "z"]].to_numpy()]))
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(PAGE_WIDTH, 3.6))
        grid = fig.add_gridspec(2, 5, width_ratios=[1, 1, 1, 1, 0.06], wspace=0.02, hspace=0.12,
                                left=0.02, right=0.91, bottom=0.05, top=0.9)
        ax = fig.add_subplot(grid[0, 0], projection="3d")
        _mesh(ax, tri, _colors(vals["truth"].to_numpy(), mapped, field_cmap, field_norm))
        _setup_3d(ax, lo, hi, labels=False, view=view)
        ax.set_title("ground truth", pad=0)
        ax = fig.add_subplot(grid[1, 0], projection="3d")
        ax.computed_zorder = False  # the path must stay visible in front of the (sorted) mesh polygons
        _mesh(ax, tri, np.tile([0.7, 0.7, 0.7, 0.5], (len(tri), 1)))
        _trajectory(ax, path, viewpoints, size=0.08 * float(np.max(phi - plo)))
        _setup_3d(ax, plo, phi, labels=True, view=view)
        ax.set_title(f"trajectory, {len(viewpoints)} images", pad=0)
        for col, stage in enumerate(stages, start=1):
            when = f"t = {times[stage]:g} s" if stage in times else stage
            for row, (kind, cmap, norm) in enumerate((("mean", field_cmap, field_norm), ("var", var_cmap, var_norm))):
                ax = fig.add_subplot(grid[row, col], projection="3d")
                _mesh(ax, tri, _colors(vals[f"{kind}_{stage}"].to_numpy(), mapped, cmap, norm))
                _setup_3d(ax, lo, hi, labels=False, view=view)
                ax.set_title(f"{'mean' if kind == 'mean' else 'variance'}, {when}", pad=0)
        fig.colorbar(ScalarMappable(field_norm, field_cmap), cax=fig.add_subplot(grid[0, 4]), label="field")
        fig.colorbar(ScalarMappable(var_norm, var_cmap), cax=fig.add_subplot(grid[1, 4]), label="variance")
        if title:
            fig.suptitle(title, fontsize=7)
    return fig


def _norm(vals: pd.DataFrame, cols: Sequence[str], mapped: np.ndarray, zero: bool) -> Normalize:
    """One colour scale over the mapped facets of several columns (so panels are comparable)."""
    data = np.concatenate([vals[c].to_numpy()[mapped] for c in cols if c in vals] or [np.zeros(1)])
    data = data[np.isfinite(data)]
    lo = 0.0 if zero or not len(data) else float(data.min())
    hi = float(data.max()) if len(data) else 1.0
    return Normalize(lo, hi if hi > lo else lo + 1.0)


def trial_3d_figure(results_dir: str | Path, records: pd.DataFrame, stem: str) -> tuple[Figure | None, str]:
    """The Fig. 5-style figure of one trial from its aux files and records, or (None, reason) when an aux file
    is missing."""
    aux = load.aux_files(results_dir, stem)
    if aux.missing():
        return None, f"trial {stem}: missing aux file(s) {', '.join(aux.missing())} in _aux/; 3D figure skipped"
    maps, times = load.read_maps(aux.maps)
    rows = records[records["stem"] == stem].sort_values("t")
    r = rows.iloc[0]
    parts = [r["scene"], r["field"], r["prior"], LABELS.get(r["planner"], r["planner"]),
             *([f"[{r['config']}]"] if r.get("config") else []), f"trial {r['trial']}"]
    title = " · ".join(str(p) for p in parts)
    fig = plot_3d(load.read_scene(aux.scene), maps, times, load.read_path(aux.path), rows, title=title)
    return fig, ""


# --- output -------------------------------------------------------------------------------------------------


def save(fig: Figure, out_dir: Path, stem: str) -> list[Path]:
    """Write fig as <stem>.png (DPI) and <stem>.pdf; returns the two paths."""
    paths = [out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"]
    with matplotlib.rc_context(STYLE):
        for p in paths:
            fig.savefig(p, dpi=DPI)
    return paths


def png_bytes(fig: Figure, dpi: int = 110) -> bytes:
    """fig rendered as PNG bytes (for `IPython.display.Image` in a notebook, whatever the backend)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def write_summary(summary: pd.DataFrame, out_dir: Path, notes: Sequence[str] = ()) -> tuple[list[Path], str]:
    """summary.csv (tidy, SUMMARY_COLUMNS) and summary.md (``notes`` first: :func:`analysis.load.notes`); returns
    the paths and the markdown text."""
    text = stats.summary_markdown(summary, notes)
    csv, md = out_dir / "summary.csv", out_dir / "summary.md"
    summary.to_csv(csv, index=False)
    md.write_text(text)
    return [csv, md], text


def write_claims(records: pd.DataFrame, out_dir: Path, times: Sequence[float], level: float,
                 bounds: pd.DataFrame | None = None) -> list[Path]:
    """claims.md beside summary.md: `analysis.claims.markdown` of the claims the records can test, after the
    records' :func:`analysis.load.notes` (and, with ``bounds`` (:func:`analysis.bound.per_trial`), each
    planner's Tr(P) / bound: :func:`analysis.bound.markdown`, and the same as bound_ratios.csv); and claims.json,
    the same table as ``ipp claims --json`` writes it (what ``ipp docs-results`` reads, so that a recipe's figures
    folder is all it needs)."""
    table, undefined = claims.evaluate(records, times, level)
    md, js = out_dir / "claims.md", out_dir / "claims.json"
    ratios = bound.ratios(bounds if bounds is not None else pd.DataFrame(), records, times)
    md.write_text(claims.markdown(table, undefined, load.notes(records)) + bound.markdown(ratios))
    js.write_text(json.dumps(claims.to_json(table), indent=1) + "\n")
    return [md, js, *bound.write_ratios(ratios, out_dir)]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = cli.Parser(prog=cli.prog("figures"), description=__doc__.splitlines()[0])
    p.add_argument("results_dir", type=Path, help="the sweep's RESULTS_DIR")
    p.add_argument("--out", type=Path, default=None, help="output folder (default RESULTS_DIR/_figures)")
    p.add_argument("--times", type=float, nargs="+", default=list(stats.DEFAULT_TIMES),
                   help="summary times in s, clipped to the budget (default 30 60 120)")
    p.add_argument("--level", type=float, default=0.95, help="confidence level of bands and CIs (default 0.95)")
    p.add_argument("--step", type=float, default=1.0, help="resampling grid step in s (default 1)")
    p.add_argument("--reference", default=None,
                   help="only the summary's pairs of this planner (default: every pair of planners)")
    p.add_argument("--baselines", nargs="*", default=None,
                   help="with --reference: only these baselines (default: every other planner)")
    p.add_argument("--no-3d", action="store_true", help="skip the 3D (Fig. 5-style) figures")
    args = p.parse_args(argv)
    if not 0 < args.level < 1:
        p.error(f"--level {args.level}: expected a confidence level in (0, 1), e.g. 0.95")
    if args.step <= 0:
        p.error(f"--step {args.step}: expected a grid step > 0 in s")
    if args.baselines is not None and args.reference is None:
        p.error("--baselines without --reference: give both, or neither for every pair")
    return args


def run(args: argparse.Namespace) -> list[Path]:
    """Everything the CLI writes; notes are printed as they come. Returns the files written."""
    records = load.load_results(args.results_dir)
    out = args.out or args.results_dir / "_figures"
    out.mkdir(parents=True, exist_ok=True)
    print(f"loaded {records['stem'].nunique()} trials ({len(records)} records) from {args.results_dir}")
    for note in load.notes(records):  # the figures' log: what their curves leave out or mix
        print(f"warning: {note}")
    failed = load.failed_trials(args.results_dir)
    if failed:
        print(f"note: {len(failed)} failed trial(s) in _failed/ are not in the figures")
    bands = stats.band(stats.resample(records, args.step), level=args.level)
    trial_bounds = bound.per_trial(bound.read(args.results_dir, out), records)  # empty without bound.json
    bounds = bound.table(trial_bounds)
    written: list[Path] = []
    for by in ("planner", "prior"):
        for name, fig, notes in curve_figures(bands, records, by, bounds):
            for note in notes:
                print(f"note: {note}")
            written += save(fig, out, name)
    summary = stats.summary_table(records, args.times, args.level, args.reference, args.baselines)
    if not bounds.empty:  # rows with planner "bound" (ipp bound's bound.json)
        summary = pd.concat([summary, bound.summary_rows(bounds, stats.SUMMARY_COLUMNS)], ignore_index=True)
    paths, text = write_summary(summary, out, load.notes(records))
    written += paths
    print(text)
    written += write_claims(records, out, args.times, args.level, trial_bounds)
    if not args.no_3d:
        written += _write_3d(args.results_dir, records, out)
    return written


def _write_3d(results_dir: Path, records: pd.DataFrame, out: Path) -> list[Path]:
    written = []
    for _, pick in pick_3d_trials(records).iterrows():
        fig, why = trial_3d_figure(results_dir, records, pick["stem"])
        if fig is None:
            print(f"note: {why}")
            continue
        written += save(fig, out, f"fig5_{slug(pick['scene'])}_{slug(pick['planner'])}_trial{pick['trial']}")
    return written


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: 0 when it ran, 2 with a one-line message on bad input (no results, a mixed group)."""
    args = parse_args(argv)
    matplotlib.use("Agg")
    written = run(args)
    print(f"wrote {len(written)} files:")
    for p in written:
        print(f"  {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
