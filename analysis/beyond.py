"""Tables and figures of the issue-16 experiments: `python -m analysis.beyond {fleet,learn} RESULTS_DIR [--out DIR]`.

- ``fleet``: per configuration (planner, UAVs, budget per UAV): Tr(P) and RMSE at 30 / 60 / 120 s and at the end
  (mean ± Student-t 95 % half-width), the replan wall time (median over every UAV's replans, and the largest), the
  closest approach of two UAVs over every trial (trial metadata ``min_separation``) and the fallbacks; written as
  ``fleet.md``; ``fleet_<scene>.png`` draws Tr(P) and RMSE against time, one column per planner.
- ``learn``: per configuration (the truth's length scale, fixed or learned): RMSE and NLL at 30 / 60 / 120 s and
  averaged over [0, T], the learned σ_f² and l at the end, the replan and learning wall times; ``learn.md``;
  ``learn_<scene>.png`` draws RMSE, NLL and the learned values against time (mean ± band), the truth's l dashed.

Reads the Parquet records only (analysis never imports the planners). Exit 0, or 2 with one ``error:`` line.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from . import cli, load, stats
from .beyond_claims import _trial_value, trial_arms, without_arm_keys

TIMES = (30.0, 60.0, 120.0)


def _ci(values) -> tuple[float, float]:
    values = np.asarray([v for v in values if np.isfinite(v)], dtype=float)
    if len(values) == 0:
        return float("nan"), float("nan")
    return float(values.mean()), (stats.ci_halfwidth(values) if len(values) > 1 else float("nan"))


def _fmt(mean: float, half: float, digits: int) -> str:
    if not np.isfinite(mean):
        return "—"
    return f"{mean:.{digits}f}" + (f" ± {half:.{digits}f}" if np.isfinite(half) else "")


def _per_replan(group: pd.DataFrame, column: str) -> np.ndarray:
    """One value of ``column`` per replan of every UAV of every trial (records repeat it on each image)."""
    rows = group[group["replan"] > 0].drop_duplicates(["stem", "uav", "replan"])
    return rows[column].to_numpy(dtype=float)


def _values(group: pd.DataFrame, metric: str, stat: str, t: float) -> list[float]:
    return [_trial_value(trial, metric, stat, t) for _, trial in group.groupby("stem", sort=True)]


def _group_row(key: tuple) -> dict:
    """The leading cells of a table row: the group's choices and its settings label (every setting: never pooled)."""
    return dict(zip(load.GROUP, key, strict=True))


def fleet_table(records: pd.DataFrame, meta: pd.DataFrame) -> pd.DataFrame:
    """One row per group (:data:`analysis.load.GROUP`, every setting): UAVs, budget per UAV and in total, Tr(P) and
    RMSE at TIMES and at the end (mean ± Student-t 95 % half-width), replan wall times, closest approach,
    fallbacks (of flown plans) and rejected plans (candidates the separation check refused: never flown; "—" when a
    trial's records predate the count)."""
    arms = trial_arms(records)
    separation = {row.stem: row.meta.get("min_separation") for row in meta.itertuples()}
    rejected = {row.stem: row.meta.get("rejected_plans") for row in meta.itertuples()}  # absent before issue 24
    rows = []
    for key, trials in arms.groupby(load.GROUP, sort=True):
        group = records[records["stem"].isin(trials["stem"])]
        uavs, budget = int(trials["uavs"].max()), float(trials["budget"].max())
        row = {**_group_row(key), "UAVs": uavs, "B per UAV (s)": f"{budget:g}", "total (s)": f"{uavs * budget:g}",
               "n": len(trials)}
        for metric, digits in (("trace", 0), ("rmse", 3)):
            label = stats.METRIC_LABELS[metric]
            for t in TIMES:
                row[f"{label} @{t:g}"] = _fmt(*_ci(_values(group, metric, "value", t)), digits) if t <= budget else "—"
            row[f"{label} @end"] = _fmt(*_ci(_values(group, metric, "value", budget)), digits)
        plan = _per_replan(group, "plan_s")
        row["replan s (median / max)"] = f"{np.median(plan):.2f} / {plan.max():.2f}" if len(plan) else "—"
        closest = [separation.get(s) for s in trials["stem"]]
        closest = [c for c in closest if c is not None]
        row["closest approach (m)"] = f"{min(closest):.2f}" if closest else "—"
        row["fallbacks"] = int(group.drop_duplicates("stem")["fallbacks"].fillna(0).sum())  # flown plans only
        counts = [rejected.get(s) for s in trials["stem"]]
        row["rejected plans"] = sum(counts) if all(c is not None for c in counts) else "—"  # never flown, not fallbacks
        rows.append(row)
    return pd.DataFrame(rows)


def learn_table(records: pd.DataFrame) -> pd.DataFrame:
    """One row per group (every setting: planner, prior, field and the truth's length scale included): fixed or
    learned, RMSE and NLL at TIMES and averaged over [0, T], the learned σ_f² and l at the end, wall times."""
    arms = trial_arms(records)
    rows = []
    for key, trials in arms.groupby(load.GROUP, sort=True):
        group = records[records["stem"].isin(trials["stem"])]
        learned = bool(trials["learned"].any())
        budget = float(trials["budget"].max())
        row = {**_group_row(key), "learns": "learned" if learned else "fixed", "n": len(trials)}
        for metric, digits in (("rmse", 3), ("nll", 2)):
            label = stats.METRIC_LABELS[metric]
            for t in TIMES:
                row[f"{label} @{t:g}"] = _fmt(*_ci(_values(group, metric, "value", t)), digits) if t <= budget else "—"
            row[f"{label} mean"] = _fmt(*_ci(_values(group, metric, "average", budget)), digits)
        ends = group.sort_values("t").groupby("stem").tail(1)
        row["σ² at end"] = _fmt(*_ci(ends["variance_hat"]), 2) if learned else "—"
        row["l at end (m)"] = _fmt(*_ci(ends["lengthscale_hat"]), 2) if learned else "—"
        plan, learn = _per_replan(group, "plan_s"), _per_replan(group, "learn_s")
        row["plan s (median)"] = f"{np.median(plan):.2f}" if len(plan) else "—"
        row["learn s (median / max)"] = f"{np.nanmedian(learn):.2f} / {np.nanmax(learn):.2f}" if learned else "—"
        rows.append(row)
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame, notes=()) -> str:
    """``table`` as a Markdown table, after one "**warning:**" line per note (:func:`analysis.load.notes`)."""
    head = list(table.columns)
    out = [f"**warning:** {note}" for note in notes] + ([""] if notes else [])
    out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |" for row in table.itertuples(index=False)]
    return "\n".join(out) + "\n"


def _save(figure, path: Path, title: str):
    """Title, lay out, write and close ``figure``; returns it (closed, its artists still readable)."""
    import matplotlib.pyplot as plt

    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    figure.savefig(path, dpi=130)
    plt.close(figure)
    return figure


def _curves(records: pd.DataFrame, metrics: tuple[str, ...], path: Path, title: str, truth=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    resampled = stats.resample(records, 1.0, metrics)
    bands = stats.band(resampled, metrics)
    figure, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
    for axis, metric in zip(axes[0], metrics, strict=True):
        for key, curve in bands[bands["metric"] == metric].groupby(load.GROUP, sort=True):
            label = f"{key[4]} {key[5]}".strip()
            axis.plot(curve["t"], curve["mean"], label=label)
            axis.fill_between(curve["t"], curve["lo"], curve["hi"], alpha=0.2)
        if truth is not None and metric == "lengthscale_hat":
            for value in truth:
                axis.axhline(value, linestyle="--", color="grey", linewidth=0.8)
        axis.set_xlabel("t (s)")
        axis.set_ylabel(stats.METRIC_LABELS.get(metric, metric))
    axes[0][0].legend(fontsize=6)
    _save(figure, path, title)


def _fleet_curves(records: pd.DataFrame, path: Path, title: str):
    """Tr(P) and RMSE against time (rows), one column per planner, mean ± 95 % band per (UAVs, budget per UAV):
    the colour is the number of UAVs, the line solid with the whole budget B per UAV (the largest budget of the
    planner's arms) and dashed with less (the equal-total-time arm, B/N each), so that a colour or style means the
    same in every panel; a dot ends each dashed curve. Returns the (closed) figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics = ("trace", "rmse")
    arms = trial_arms(records).groupby(load.GROUP, sort=True).agg(uavs=("uavs", "max"),
                                                                         budget=("budget", "max"))
    shape = {key: (int(a.uavs), float(a.budget)) for key, a in zip(arms.index, arms.itertuples(), strict=True)}
    bands = stats.band(stats.resample(records, 1.0, metrics), metrics)
    planners = sorted(bands["planner"].unique())
    # A curve per group: its label names the choices and settings beyond UAVs and budget that vary in the figure.
    varying = [c for c in ("experiment", "field", "prior") if bands[c].nunique() > 1]
    figure, axes = plt.subplots(len(metrics), len(planners), figsize=(4.0 * len(planners), 3.0 * len(metrics)),
                                squeeze=False, sharex=True, sharey="row")
    for column, planner in enumerate(planners):
        mine = bands[bands["planner"] == planner]
        keys = sorted({k for k in shape if k[4] == planner}, key=lambda k: (shape[k][0], -shape[k][1], k))
        whole = max(shape[k][1] for k in keys)
        for row, metric in enumerate(metrics):
            axis = axes[row][column]
            for key in keys:
                uavs, budget = shape[key]
                curve = mine[(mine["metric"] == metric)
                             & np.logical_and.reduce([mine[c] == v for c, v in zip(load.GROUP, key, strict=True)])]
                colour = f"C{(uavs - 1) % 10}"
                dashed = budget < whole
                rest = without_arm_keys(key[5], ("fleet.size", "budget"))
                extra = " ".join([*(str(v) for c, v in zip(load.GROUP, key, strict=False) if c in varying),
                                  *([f"[{rest}]"] if rest else [])])
                axis.plot(curve["t"], curve["mean"], color=colour, linestyle="--" if dashed else "-",
                          label=f"{uavs} × {budget:g} s" + (f" {extra}" if extra else ""))
                if dashed:  # its curve runs under the solid one of its colour until B/N: mark where it ends
                    axis.plot(curve["t"].iloc[-1:], curve["mean"].iloc[-1:], "o", color=colour, markersize=4)
                axis.fill_between(curve["t"], curve["lo"], curve["hi"], color=colour, alpha=0.15)
            axis.set_title(planner if row == 0 else "", fontsize=9)
            axis.set_ylabel(stats.METRIC_LABELS.get(metric, metric) if column == 0 else "")
            axis.set_xlabel("t (s)" if row == len(metrics) - 1 else "")
        axes[0][column].legend(fontsize=7, title="UAVs × B per UAV", title_fontsize=7)
    return _save(figure, path, title)


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: 0 when it wrote the table and figures, 2 with one line on bad input."""
    parser = cli.Parser(prog=cli.prog("beyond"), description=__doc__.splitlines()[0])
    parser.add_argument("experiment", choices=("fleet", "learn"))
    parser.add_argument("results_dir", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="folder of the table and figures (default "
                        "RESULTS_DIR/_figures)")
    args = parser.parse_args(argv)
    out = args.out or args.results_dir / "_figures"
    records = load.load_results(args.results_dir)
    out.mkdir(parents=True, exist_ok=True)
    if args.experiment == "fleet":
        table = fleet_table(records, load.load_metadata(args.results_dir))
        for scene, part in records.groupby("scene"):
            _fleet_curves(part, out / f"fleet_{scene}.png", f"fleet, {scene}: solid B per UAV, dashed B/N")
    else:
        table = learn_table(records)
        for scene, part in records.groupby("scene"):
            learned = part[part["variance_hat"].notna()]
            _curves(part, ("rmse", "nll"), out / f"learn_{scene}.png", f"fixed vs learned, {scene}")
            if len(learned):
                truth = sorted({float(c.split("field.lengthscale=")[1].split(",")[0])
                                for c in learned["config"].unique() if "field.lengthscale=" in c})
                _curves(learned, ("variance_hat", "lengthscale_hat"), out / f"learned_{scene}.png",
                        f"learned hyperparameters, {scene} (truth's l dashed)", truth)
    text = markdown(table, load.notes(records))
    print(text)
    return cli.write_output("--out", out / f"{args.experiment}.md", text)


if __name__ == "__main__":
    sys.exit(main())
