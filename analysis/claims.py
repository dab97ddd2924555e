"""The paper's claims tested on a results dir: `python -m analysis.claims RESULTS_DIR [--json FILE] [--level 0.95]`.

Every claim is a mean per-trial difference with a Student-t confidence interval (t.ppf((1 + level)/2, n − 1) ·
sd / √n, :func:`analysis.stats.ci_halfwidth`'s formula) and a verdict from the side the interval lies on:

- Fig. 4 — every planner against every other planner of the records (the paper's ipp < coverage and ipp < random,
  and so a user's planner like the built-ins), in Tr(P) and RMSE at 30 / 60 / 120 s and in the normalised area
  under the curve over [0, T] (:func:`analysis.stats.normalised_area`): paired per trial (seed, trial) with the
  prior, scene, field and every other setting fixed (:func:`analysis.stats.paired_differences`, ``by="planner"``).
  Of a pair, the one earlier in :func:`analysis.arms.order` (ipp, coverage, random, then the others by name) is
  the claimed lower: "a < b"; its verdict ``fails`` says b is lower.
- Fig. 6 — every prior against every other in RMSE (same times and area; the paper's mGP < identity and
  mGP < SPD), paired across priors with the planner and every other setting fixed (``by="prior"``).
- Fig. 8 — Tr(P) and RMSE fall over the mission: per trial value(T) − value(0), T the group's horizon (its flight
  budget), values by zero-order hold (value(0) is the map after the first image, taken at the start pose at
  t = 0); tested on every group (one planner, prior and setting), not only the airliner's.

Beyond the paper (issue 16), when the results hold the arms:

- Fleet — N UAVs (``fleet.size``, the records' ``uav`` column) against one, every other setting equal, paired per
  trial: with the same budget B per UAV, in Tr(P) and RMSE at the requested times and in the normalised area
  ("N UAVs < 1 UAV"); with the same total flight time, N UAVs with B/N each against one with B, each at the end of
  its own mission (stat ``end``, t = the fleet's horizon B/N; "N UAVs × B/N < 1 UAV × B").
- Learn — hyperparameters learned in flight (``prior.learn=true``, the records' ``variance_hat``) against fixed,
  every other setting equal (the truth's length scale included), in RMSE and NLL at the requested times and their
  time-average over [0, T] (stat ``average``; NLL can be negative, so no normalised area).

Lower is better in every metric here (Tr(P), RMSE, NLL): every claim is "a < b", a difference a − b below 0.
Verdicts: ``holds`` when the CI lies entirely on the claimed side of 0 (< 0 for every claim here), ``fails`` when it
lies entirely on the other side, ``inconclusive`` when it includes 0 (or is undefined: n < 2).

``by construction`` instead of a verdict, listed apart and not counted: a Tr(P) claim that cannot fail. With fixed
hyperparameters the Kalman update only subtracts variance, and Tr(P) depends only on which images were taken (R
depends on the range only), never on the values read: so Tr(P) is lower, or equal, whenever one arm's images up
to its time include the other's (:func:`sees_more`). That is Fig. 8's "Tr(P) falls" of every group that does not
learn its hyperparameters (the images up to T include those up to 0), and a fleet claim at a time before the
fleet's UAV 0 left the single UAV's path (it plans first, from the same map and draws). With learned
hyperparameters (``prior.learn=true``) the prior itself changes in flight and every claim is a verdict.

A claim is listed only where the results hold both arms; requested times beyond a group's horizon are skipped (not
clipped). Groups are the loader's (:data:`analysis.load.GROUP`, settings included): configurations are never pooled.

Output, one line per claim, then a count::

    holds         Fig.4  ipp < coverage  Tr(P)  @30 s  Δ = -866 ± 47  (n=30)  [planners cylinder heat mgp]

Exit status 0 when it ran (whatever the verdicts), 2 on bad input (one line ``error: ...``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from . import arms, bound, cli, load, stats
from .beyond_claims import (  # noqa: F401  (re-exported: the claims' public names stay importable from here)
    FLEET,
    IMAGE_POSE,
    LEARN,
    POSE_DECIMALS,
    _trial_value,
    beyond_claims,
    sees_more,
    trial_arms,
    without_arm_keys,
)
from .cli import InputError, write_atomic, write_output  # noqa: F401  (re-exported)

VERDICTS = ("holds", "fails", "inconclusive")
BY_CONSTRUCTION = "by construction"
"""The verdict column of a claim that cannot fail (module docstring): listed apart, not counted as a verdict."""
LOWER = -1
"""The claimed side of every paper claim here: the difference is below 0 (the claimed better arm is lower)."""
PAIRED = (("Fig.4", "planner", ("trace", "rmse")), ("Fig.6", "prior", ("rmse",)))
"""(figure, compared config group, metrics) of the paired claims: every pair of the group's values in the records
(:func:`analysis.arms.pairs`), the earlier in :func:`analysis.arms.order` claimed lower."""
FIG8_METRICS = ("trace", "rmse")
KEYS = [*load.GROUP, "baseline", "baseline_config"]
"""Group keys of a claim: the claimed arm's GROUP (for Fig. 8 the group itself), the rival and its settings label
("" for Fig. 8)."""
COLUMNS = ["verdict", "figure", "claim", "metric", "stat", "t", "mean", "half", "lo", "hi", "n", "level", *KEYS,
           "by_construction"]


def direction(mean: float, half: float) -> int:
    """The side of 0 a confidence interval mean ± half lies on: −1 (entirely below), +1 (entirely above), 0 when it
    includes 0 or is undefined (NaN half-width: n < 2)."""
    if not (np.isfinite(mean) and np.isfinite(half)):
        return 0
    if mean + half < 0:
        return -1
    if mean - half > 0:
        return 1
    return 0


def verdict(mean: float, half: float, side: int = LOWER) -> str:
    """``holds`` when the CI lies entirely on the claimed `side` of 0, ``fails`` entirely on the other side,
    ``inconclusive`` otherwise."""
    d = direction(mean, half)
    return "holds" if d == side else "fails" if d == -side else "inconclusive"


def at_requested(values: pd.DataFrame, times: Iterable[float]) -> pd.DataFrame:
    """`stats.trial_values` rows without the point values it clipped to a horizon (a requested 120 s in a 100 s
    group becomes t = 100 there): a time beyond a group's horizon is not a claim about that time."""
    wanted = {float(t) for t in times}
    keep = (values["stat"] != "value") | values["t"].isin(wanted)
    return values[keep]


def undefined_values(values: pd.DataFrame) -> int:
    """Per-trial values that are NaN (a curve undefined at t = 0, or a zero value at t = 0 for the area): the
    aggregation leaves them out, so callers report the count."""
    return int(values["value"].isna().sum()) if len(values) else 0


def paired(
    values: pd.DataFrame,
    by: str,
    reference: str | None,
    baselines: Sequence[str] | None,
    metrics: Sequence[str],
    level: float,
) -> pd.DataFrame:
    """Paired differences reference − baseline of the per-trial `values` (`stats.trial_values` output, already
    restricted with :func:`at_requested`) for the given metrics: `stats.paired_differences` rows (KEYS, metric,
    stat, t, n, mean, std, half). ``reference=None``: every pair of the values of `by` (:func:`stats.pairs_of`)."""
    part = values[values["metric"].isin(metrics)]
    return stats.paired_differences(part, reference, baselines, level, by=by)


def mission_changes(records: pd.DataFrame, metrics: Sequence[str] = FIG8_METRICS) -> pd.DataFrame:
    """Fig. 8's per-trial change over the mission: value(T) − value(0) of each metric by zero-order hold, T the
    group's horizon (:func:`analysis.stats.horizons`). Rows: trial_keys + metric, stat ("change"), t (T), value."""
    keys = stats.trial_keys(records)
    rows = []
    for gkey, group in records.groupby(load.GROUP, sort=True):
        horizon = stats.horizons(group)[gkey]
        for tkey, trial in group.groupby(keys, sort=True):
            base = dict(zip(keys, tkey, strict=True))
            for m in metrics:
                start, end = stats.zoh(trial["t"], trial[m], [0.0, horizon])
                rows.append({**base, "metric": m, "stat": "change", "t": horizon, "value": end - start})
    return pd.DataFrame(rows)


def _paired_claims(values: pd.DataFrame, level: float) -> list[dict]:
    out = []
    for figure, by, metrics in PAIRED:
        diffs = paired(values, by, None, None, metrics, level)
        for _, r in diffs.iterrows():
            out.append({**{k: r[k] for k in KEYS}, "figure": figure, "claim": f"{r[by]} < {r['baseline']}",
                        "metric": r["metric"], "stat": r["stat"], "t": float(r["t"]), "mean": float(r["mean"]),
                        "half": float(r["half"]), "n": int(r["n"])})
    return out


def learning_groups(records: pd.DataFrame) -> set[tuple]:
    """GROUP keys of the groups that learn their hyperparameters in flight (a trial recorded ``variance_hat``)."""
    if "variance_hat" not in records:
        return set()
    learned = records[records["variance_hat"].notna()]
    return set(learned.drop_duplicates(load.GROUP)[load.GROUP].itertuples(index=False, name=None))


def _mission_claims(records: pd.DataFrame, level: float) -> tuple[list[dict], int]:
    changes = mission_changes(records)
    summary = stats.summarise(changes, level)
    learning = learning_groups(records)
    out = [{**{k: r[k] for k in load.GROUP}, "baseline": "", "baseline_config": "", "figure": "Fig.8",
            "claim": f"{r['planner']} falls", "metric": r["metric"], "stat": r["stat"], "t": float(r["t"]),
            "mean": float(r["mean"]), "half": float(r["half"]), "n": int(r["n"]),
            "by_construction": r["metric"] == "trace" and tuple(r[k] for k in load.GROUP) not in learning}
           for _, r in summary.iterrows()]
    return out, undefined_values(changes)


def evaluate(records: pd.DataFrame, times: Iterable[float] = stats.DEFAULT_TIMES,
             level: float = 0.95) -> tuple[pd.DataFrame, int]:
    """Every testable claim of the records (a `load.load_results` table) as a table of COLUMNS, and the number of
    per-trial values left out because they are undefined (NaN). A claim that cannot fail has verdict
    :data:`BY_CONSTRUCTION` (and ``by_construction`` True).

    Rows are sorted by figure, group, claim, metric, stat and time; `lo`/`hi` are mean ∓ half.
    """
    check_level(level)
    times = list(times)
    values = at_requested(stats.trial_values(records, times, ("trace", "rmse")), times)
    rows = _paired_claims(values, level)
    mission, undefined = _mission_claims(records, level)
    rows += mission
    rows += beyond_claims(records, times, level)
    undefined += undefined_values(values)
    table = pd.DataFrame(rows, columns=[c for c in COLUMNS if c not in ("verdict", "lo", "hi", "level")])
    table["by_construction"] = table["by_construction"].eq(True)  # absent (paired claims): a verdict
    table["lo"], table["hi"] = table["mean"] - table["half"], table["mean"] + table["half"]
    table["verdict"] = [BY_CONSTRUCTION if c else verdict(m, h)
                        for m, h, c in zip(table["mean"], table["half"], table["by_construction"], strict=True)]
    table["level"] = level
    stat_order = table["stat"].map({"value": 0, "area": 1, "change": 2, "average": 3, "end": 4})
    table = table.assign(_s=stat_order, _m=table["metric"].map({"trace": 0, "rmse": 1, "nll": 2}))
    table = table.assign(**_arm_keys(table))
    order = ["by_construction", "figure", "experiment", "scene", "field", "_prior", "_planner", "config", "_baseline",
             "baseline_config", "_m", "_s", "t"]
    table = table.sort_values(order, kind="stable").drop(columns=["_s", "_m", *_arm_keys(table)])
    table = table.reset_index(drop=True)
    table["n"] = table["n"].astype("int64")
    return table[COLUMNS], undefined


def _arm_keys(table: pd.DataFrame) -> dict[str, list]:
    """Sort keys of the arm columns: in a paired claim the compared group and the baseline by
    :func:`analysis.arms.rank` (ipp's claims before coverage's, as the paper lists them), every other by name."""
    compared = table["figure"].map({figure: by for figure, by, _ in PAIRED}).tolist()

    def key(value, by) -> tuple:
        return arms.rank(value, by) if isinstance(by, str) else (2, 0, str(value))

    keys = {f"_{col}": [key(v, by if by == col else None) for v, by in zip(table[col], compared, strict=True)]
            for col in arms.COMPARED}
    keys["_baseline"] = [key(v, by) for v, by in zip(table["baseline"], compared, strict=True)]
    return keys


def check_level(level: float) -> None:
    """Raise InputError unless 0 < level < 1."""
    if not (isinstance(level, int | float) and math.isfinite(level) and 0 < level < 1):
        raise InputError(f"--level {level}: expected a confidence level in (0, 1), e.g. 0.95")


# --- formatting ---------------------------------------------------------------------------------------------


def decimals(half: float, mean: float) -> int:
    """Decimals that show the half-width to 2 significant digits (the mean to the same place); 4 significant
    digits of the mean when the half-width is 0 to rounding (every pair the same difference) or undefined."""
    scale = max(abs(mean), 1e-300) if np.isfinite(mean) else 1.0
    ref, sig = (half, 2) if np.isfinite(half) and half > 1e-9 * scale else (abs(mean), 4)
    if not np.isfinite(ref) or ref == 0:
        return 0
    return int(min(12, max(0, sig - 1 - math.floor(math.log10(ref)))))


def number(x: float, places: int) -> str:
    """x with `places` decimals, without the sign of a value that rounds to 0 ("0.000", not "-0.000")."""
    text = f"{x:.{places}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def delta(mean: float, half: float) -> str:
    """"Δ = -866 ± 47" (the half-width to 2 significant digits); "Δ = -866.4 (no CI)" when n < 2."""
    if not np.isfinite(mean):
        return "Δ = undefined"
    d = decimals(half, mean)
    if not np.isfinite(half):
        return f"Δ = {number(mean, d)} (no CI)"
    return f"Δ = {number(mean, d)} ± {number(half, d)}"


def stat_label(stat: str, t: float) -> str:
    """"@30 s", "area" (normalised, over [0, T]) or "@120 s − @0 s" (Fig. 8's change over the mission)."""
    if stat == "area":
        return "area"
    if stat == "change":
        return f"@{t:g} s − @0 s"
    if stat == "average":
        return f"mean over [0, {t:g} s]"
    if stat == "end":
        return f"@end (B/N = {t:g} s)"
    return f"@{t:g} s"


def group_label(row: pd.Series | dict) -> str:
    """The fixed choices of a claim: "[experiment scene field prior]" (Fig. 4), "[... planner]" (Fig. 6), both
    for Fig. 8; then the settings labels when set ("{budget=60}", "{a | b}" when the two arms' labels differ)."""
    if row["figure"] == "Fig.4":
        fixed = ["experiment", "scene", "field", "prior"]
    elif row["figure"] == "Fig.6":
        fixed = ["experiment", "scene", "field", "planner"]
    elif row["figure"] in (FLEET, LEARN):
        fixed = ["experiment", "scene", "field", "prior", "planner"]
    else:
        fixed = ["experiment", "scene", "field", "prior"]
    text = "[" + " ".join(str(row[c]) for c in fixed) + "]"
    config, other = str(row["config"] or ""), str(row["baseline_config"] or "")
    if config or other:
        text += " {" + (config if config == other or row["figure"] == "Fig.8" else f"{config} | {other}") + "}"
    return text


def cells(row: pd.Series | dict) -> list[str]:
    """The fields of one claim line: verdict, figure, claim, metric, stat, Δ, n, group."""
    return [row["verdict"], row["figure"], row["claim"], stats.METRIC_LABELS.get(row["metric"], row["metric"]),
            stat_label(row["stat"], row["t"]), delta(row["mean"], row["half"]), f"(n={row['n']})",
            group_label(row)]


def _aligned(table: pd.DataFrame) -> list[str]:
    rows = [cells(r) for _, r in table.iterrows()]
    if not rows:
        return []
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]) - 1)]
    return ["  ".join([*(c.ljust(w) for c, w in zip(r[:-1], widths, strict=True)), r[-1]]).rstrip() for r in rows]


CONSTRUCTION_HEAD = ("by construction (cannot fail, not verdicts: Tr(P) with fixed hyperparameters only falls as "
                     "images are added):")


def lines(table: pd.DataFrame) -> list[str]:
    """One aligned text line per claim (columns separated by two spaces): the verdicts, then, under
    :data:`CONSTRUCTION_HEAD`, the claims that hold by construction."""
    apart = table["by_construction"] if "by_construction" in table else pd.Series(False, index=table.index)
    rest = _aligned(table[apart])
    return _aligned(table[~apart]) + ([CONSTRUCTION_HEAD, *rest] if rest else [])


def footer(table: pd.DataFrame, undefined: int = 0) -> str:
    """"N claims testable: a hold, b fail, c inconclusive (95 % CI, Student t with n − 1 dof)" (+ the claims that
    hold by construction, not counted; + undefined)."""
    level = float(table["level"].iloc[0]) if len(table) else None
    apart = int((table["verdict"] == BY_CONSTRUCTION).sum()) if len(table) else 0
    counts = table["verdict"].value_counts() if len(table) else pd.Series(dtype="int64")
    text = (f"{len(table) - apart} claims testable: {counts.get('holds', 0)} hold, {counts.get('fails', 0)} fail, "
            f"{counts.get('inconclusive', 0)} inconclusive")
    if level is not None:
        text += (f" ({level:.0%} CI of the mean paired per-trial difference a − b, Student t with n − 1 dof; "
                 "a < b: a lower, i.e. better)")
    if apart:
        text += f"; {apart} more hold by construction (listed apart, not verdicts)"
    if undefined:
        text += f"; {undefined} per-trial values were undefined (no record at t = 0) and left out"
    return text


def markdown(table: pd.DataFrame, undefined: int = 0, notes: Sequence[str] = ()) -> str:
    """The claims as Markdown tables (the same fields as :func:`lines`): the verdicts, then the claims that hold
    by construction; then the count line. ``notes`` (:func:`analysis.load.notes`) come first as warning lines."""
    head = ["verdict", "figure", "claim", "metric", "stat", "Δ (mean ± CI)", "n", "group"]

    def rows(part: pd.DataFrame) -> list[str]:
        out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for _, r in part.iterrows():
            c = cells(r)
            c[5] = c[5].removeprefix("Δ = ")
            c[6] = str(r["n"])
            out.append("| " + " | ".join(x.replace("|", "\\|") for x in c) + " |")
        return out

    apart = table["verdict"] == BY_CONSTRUCTION
    text = [f"**warning:** {note}" for note in notes] + ([""] if notes else []) + rows(table[~apart])
    if apart.any():
        text += ["", CONSTRUCTION_HEAD, "", *rows(table[apart])]
    return "\n".join([*text, "", footer(table, undefined)]) + "\n"


def _plain(value):
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN
    return value


def to_json(table: pd.DataFrame) -> list[dict]:
    """The claims as a list of dicts (claim, figure, metric, stat, t, mean, half, lo, hi, n, verdict, level and the
    group keys KEYS); NaN as null."""
    return [{k: _plain(v) for k, v in row.items()} for row in table.to_dict("records")]


# --- CLI ----------------------------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = cli.Parser(prog=cli.prog("claims"), description=__doc__.splitlines()[0])
    p.add_argument("results_dir", type=Path, help="the sweep's RESULTS_DIR")
    p.add_argument("--json", type=Path, default=None, help="also write the claims as a JSON list of dicts")
    p.add_argument("--level", type=float, default=0.95, help="confidence level of the CIs (default 0.95)")
    p.add_argument("--times", type=float, nargs="+", default=list(stats.DEFAULT_TIMES),
                   help="times in s (default 30 60 120); times beyond a group's budget are skipped")
    args = p.parse_args(argv)
    check_level(args.level)
    return args


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: prints one line per claim and the count; exit 0 when it ran, 2 on bad input."""
    args = parse_args(argv)
    records = load.load_results(args.results_dir)
    table, undefined = evaluate(records, args.times, args.level)
    for note in load.notes(records):
        print(f"warning: {note}")
    for line in lines(table):
        print(line)
    print(footer(table, undefined))
    # Tr(P) / bound where `ipp bound` wrote RESULTS_DIR/_figures/bound.json: a ratio shown, not a verdict
    ratio = bound.markdown(bound.ratios(bound.per_trial(bound.read(args.results_dir), records), records, args.times))
    if ratio:
        print(ratio, end="")
    if args.json is not None:
        return write_output("--json", args.json, json.dumps(to_json(table), indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
