"""Do two result folders of the same sweep, made under two numeric environments, agree? (issue 24, item 1)

``python -m analysis.dispatch A_DIR B_DIR [--times 30 60 120]`` pairs the trials of A and B by (prior, planner,
settings label, seed, trial) and prints, per (prior, planner, settings label; the label only when a folder holds
several settings of one planner, e.g. max_range 12 and 16):

- how many trials made **identical decisions**: the same image times, poses within 1e-9 and the same planner notes;
- the largest difference of any recorded float column over those trials relative to that column's magnitude
  (wall-time columns excluded);
- at each time, the paired mean difference A − B of Tr(P) and RMSE with its 95 % Student-t half-width, and whether
  0 is inside it (a difference below 1e-9 of the value is round-off and counts as 0): the statistical agreement
  for planners whose decisions can differ, e.g. CMA-ES on the airliner.

Trials are paired by seed as the sweep made them (common random numbers), so the paired interval is the right one.
Exit 2 with one line when a folder holds no trials, or when a folder mixes code versions or numeric environments
(the comparison would then not be of two environments).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

from . import cli, load, stats

WALL_COLUMNS = ("plan_s", "learn_s")
"""Recorded columns that are wall times: they differ between any two runs."""
POSE_ATOL = 1e-9  # m / rad: poses that agree to this are the same decision (the tie rules' own scale, ipp.ties)
FLOAT_FLOOR = 1e-300
ROUND_OFF = 1e-9
"""A mean difference within this fraction of the mean value is round-off: it counts as 0 (inside any interval,
also the zero-width one of a planner whose path does not depend on the field)."""


ALIASES = ("options.",)
"""Setting keys left out of the labels that pair groups across folders: the deprecated ``options.*`` names that
records before the typed config (issue 25) carry beside ``planner.*``, and newer records do not."""


def _labels(flats: dict[Path, dict[str, str]], groups: dict[Path, tuple[str, str]]) -> dict[Path, str]:
    """Per trial file, the label of its settings among the trials of its (prior, planner): the settings that differ
    (:func:`analysis.load.setting_labels`) without :data:`ALIASES`; "" for a single setting."""
    out = {}
    for group in set(groups.values()):
        paths = [p for p in flats if groups[p] == group]
        distinct = list({load._digest(flats[p]): flats[p] for p in paths}.values())
        labels = dict(zip((load._digest(f) for f in distinct), load.setting_labels(distinct), strict=True))
        for p in paths:
            parts = labels[load._digest(flats[p])].split(", ")
            out[p] = ", ".join(x for x in parts if x and not x.startswith(ALIASES))
    return out


def trials(folder: Path) -> tuple[dict[tuple, tuple[pd.DataFrame, dict]], str, str]:
    """``{(prior, planner, setting, seed, trial): (records, metadata)}`` of a folder (``setting``: :func:`_labels`, so
    a folder of ipp at 12 m and at 16 m pairs each with its own), with its one code version and numeric
    environment id (ValueError naming the folder if it has no trials, mixes either, or holds one key twice)."""
    read, flats, groups = {}, {}, {}
    for path in load.trial_files(folder):
        records, meta = load.read_trial(path), load.read_metadata(path)
        read[path], flats[path] = (records, meta), load.settings(meta)
        groups[path] = (str(records.prior.iloc[0]), str(records.planner.iloc[0]))
    if not read:
        raise ValueError(f"{folder}: no trial files, expected a sweep's results folder")
    labels, found, names = _labels(flats, groups), {}, {}
    for path, (records, meta) in read.items():
        key = (*groups[path], labels[path], int(records.seed.iloc[0]), int(records.trial.iloc[0]))
        if key in found:
            raise ValueError(f"{folder}: {names[key]} and {path.name} are trial {key[-1]} of "
                             f"{' / '.join(x for x in key[:3] if x)}, expected one file per trial")
        found[key], names[key] = (records, meta), path.name
    for key in ("code_version", "numeric_env_id"):
        values = {str(meta.get(key)) for _, meta in found.values()}
        if len(values) != 1:
            raise ValueError(f"{folder}: trials of {len(values)} values of {key} ({', '.join(sorted(values))}), "
                             "expected one")
    _, meta = next(iter(found.values()))
    return found, str(meta.get("code_version")), str(meta.get("numeric_env_id"))


def same_decisions(a: pd.DataFrame, b: pd.DataFrame, meta_a: dict, meta_b: dict) -> bool:
    """Image times equal, poses within :data:`POSE_ATOL`, planner notes equal."""
    poses = ["x", "y", "z", "yaw"]
    return (len(a) == len(b) and np.array_equal(a.t.to_numpy(), b.t.to_numpy())
            and np.allclose(a[poses].to_numpy(), b[poses].to_numpy(), rtol=0, atol=POSE_ATOL)
            and meta_a.get("planner_notes") == meta_b.get("planner_notes"))


def largest_relative_difference(a: pd.DataFrame, b: pd.DataFrame) -> float:
    """max |a − b| / scale over the float columns both record, wall times excluded, with scale = the largest |b| of
    that column in the trial: relative to the column's magnitude, so a coordinate that passes near 0 (x = −4e-9 m
    on a 10 m tank) does not turn a 1e-15 m round-off into a large ratio. NaN where both are NaN is equal."""
    worst = 0.0
    for column in a.columns:
        if column in WALL_COLUMNS or column not in b or a[column].dtype.kind != "f":
            continue
        x, y = a[column].to_numpy(), b[column].to_numpy()
        both = np.isfinite(x) & np.isfinite(y)
        if not np.array_equal(np.isnan(x), np.isnan(y)):
            return float("inf")
        if both.any():
            scale = max(float(np.max(np.abs(y[both]))), FLOAT_FLOOR)
            worst = max(worst, float(np.max(np.abs(x[both] - y[both]))) / scale)
    return worst


def value(records: pd.DataFrame, metric: str, t: float) -> float:
    """``metric`` at time ``t`` (zero-order hold: the last image at or before t), as every figure reads it."""
    return float(stats.zoh(records.t.to_numpy(), records[metric].to_numpy(), [t])[0])


def compare(a_dir: Path, b_dir: Path, times: list[float], level: float = 0.95) -> tuple[pd.DataFrame, dict]:
    """One row per (prior, planner, setting, metric, t): n paired trials, identical decisions, the largest relative
    difference over the identical trials, the mean paired difference A − B and its Student-t half-width; plus the
    two folders' provenance ``{"A": (code_version, numeric_env_id), "B": ...}``."""
    a, code_a, env_a = trials(a_dir)
    b, code_b, env_b = trials(b_dir)
    rows = []
    for group in sorted({key[:3] for key in a}):
        keys = sorted(key for key in a if key[:3] == group and key in b)
        same = [same_decisions(a[k][0], b[k][0], a[k][1], b[k][1]) for k in keys]
        identical = [k for k, s in zip(keys, same, strict=True) if s]
        worst = max((largest_relative_difference(a[k][0], b[k][0]) for k in identical), default=np.nan)
        for metric in ("trace", "rmse"):
            for t in times:
                d = np.array([value(a[k][0], metric, t) - value(b[k][0], metric, t) for k in keys])
                half = stats.ci_halfwidth(d, level) if len(d) > 1 else np.nan
                level_a = np.mean([abs(value(a[k][0], metric, t)) for k in keys])
                inside = abs(d.mean()) <= max(half if half > 0 else 0.0, ROUND_OFF * level_a)
                rows.append({"prior": group[0], "planner": group[1], "setting": group[2], "metric": metric, "t": t,
                             "n": len(keys), "identical": int(sum(same)), "max_rel_diff": worst, "level": level_a,
                             "mean": float(d.mean()), "half": half, "zero_inside": bool(inside)})
    return pd.DataFrame(rows), {"A": (code_a, env_a), "B": (code_b, env_b)}


@cli.command
def main(argv: list[str] | None = None) -> int:
    """CLI entry point: 0 when it compared, 2 with one line on bad input."""
    parser = cli.Parser(prog=cli.prog("dispatch"), description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    parser.add_argument("--times", type=float, nargs="+", default=[30.0, 60.0, 120.0])
    args = parser.parse_args(argv)
    try:
        table, provenance = compare(args.a, args.b, args.times)
    except ValueError as err:  # a folder without trials, or mixing code versions / environments
        raise cli.InputError(str(err)) from None
    for side, (code, env) in provenance.items():
        print(f"{side}: code_version {code[:12]}, numeric environment {env}")
    if provenance["A"][0] != provenance["B"][0]:
        print("warning: the two folders ran different code versions: this is not a comparison of environments")
    for (prior, planner, setting), group in table.groupby(["prior", "planner", "setting"], sort=True):
        first = group.iloc[0]
        name = f"{prior} / {planner}" + (f" [{setting}]" if setting else "")
        print(f"{name}: identical decisions in {first.identical} of {first.n} trials; largest relative difference "
              f"over those {first.max_rel_diff:.1e}")
        for row in group.itertuples():
            inside = "inside" if row.zero_inside else "OUTSIDE"
            print(f"    {row.metric} @{row.t:g} s: A − B = {row.mean:+.4g} ± {row.half:.3g} "
                  f"({inside} the 95 % CI of 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
