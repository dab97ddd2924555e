"""The ablation of every difference between the paper's protocol and the authors': its plan and its table.

The plan (run by `experiments/ablation.sh RESULTS_DIR [overrides]`, whose driver `experiments/ablation.py` takes
the differences from `ipp.protocol.switches()`): the two bases ``protocol=authors`` and ``protocol=paper``, then
from each base every switch set to the other protocol's value, one at a time — ``authors + sensor.noise_sim=paper``
is ``protocol=authors sensor.noise_sim=paper`` — each a sweep of 3 planners on the tank (:data:`DEFAULTS`), all
into one RESULTS_DIR under one experiment name, so a configuration that is equal to one already run has the same
config hash and its trials are reused by the sweep's resume. The driver writes the switches to
RESULTS_DIR/:data:`MANIFEST` (the loader skips "_" files).

The table (`python -m analysis.ablation table RESULTS_DIR [--out FILE.md]`): a trial belongs to a configuration when
its recorded settings have the configuration's value of every switch — the base's, except the switched one (a
switch key a trial does not record, e.g. a planner setting coverage has not, fits either value: that trial is the
same whichever value it is). Per configuration, the paired per-trial differences a − b of every pair of planners
in the records (ipp − coverage, ipp − random, coverage − random: :func:`analysis.arms.pairs`) in Tr(P) and RMSE at
30 / 60 / 120 s with their Student-t CIs (:func:`analysis.claims.paired`), each marked with
its direction (:func:`analysis.claims.direction`: "<" CI below 0, ">" above, "≈" includes 0), and a column naming
the cells whose direction differs from the base's: which deviations change the paper's conclusions, and by how
much.

Like all of analysis/, this module is independent of the ipp package: the switches come from the manifest.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import arms, claims, cli, load, stats

MANIFEST = "_ablation.json"
PROTOCOLS = ("authors", "paper")
"""The two bases, in the order the plan runs them."""
DEFAULTS = {"scene": "cylinder", "prior": "mgp", "planner": "ipp,coverage,random", "trials": "30",
            "experiment_name": "ablation"}
"""Overrides of every ablation sweep (the tank, mGP, 3 planners, 30 trials); extra overrides of the same key win."""
METRICS = ("trace", "rmse")
MARKS = {-1: "<", 0: "≈", 1: ">"}

Switch = tuple[str, object, object]
"""(override key, paper value, authors value)."""


InputError = cli.InputError  # bad input for the ablation (reported as one line, exit 2)


@dataclass(frozen=True)
class Run:
    """One configuration of the ablation: a base protocol and optionally one switch set to the other's value."""

    base: str
    key: str | None = None
    value: object = None

    @property
    def label(self) -> str:
        """"authors" or "authors + sensor.noise_sim=paper"."""
        return self.base if self.key is None else f"{self.base} + {self.key}={override_value(self.value)}"

    def overrides(self) -> list[str]:
        """The Hydra overrides that make this configuration (before DEFAULTS and the extra overrides)."""
        out = [f"protocol={self.base}"]
        return out if self.key is None else [*out, f"{self.key}={override_value(self.value)}"]


def override_value(value: object) -> str:
    """A value as a Hydra override types it: true/false, null, 4, 0.5, [1,2], plain strings."""
    if isinstance(value, str):
        # Hydra reads "a,b" as a sweep and spaces or brackets as syntax: quote anything but a plain word.
        return value if re.fullmatch(r"[\w./:-]+", value) else "'" + value.replace("'", "\\'") + "'"
    if isinstance(value, float) and value.is_integer():
        return repr(value)  # 4.0 stays a float
    return json.dumps(value, separators=(",", ":"))


def _same(a: object, b: object) -> bool:
    """Equality of recorded values as the config means them: 4 == 4.0, but True is not 1."""
    if isinstance(a, bool) or isinstance(b, bool):
        return isinstance(a, bool) and isinstance(b, bool) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return float(a) == float(b)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def check_switches(switches: Sequence) -> tuple[list[Switch], list[str]]:
    """Validated switches (key: a non-empty dotted override key, once each) without those whose two values are equal,
    and the keys left out for that reason."""
    out, equal, seen = [], [], set()
    for item in switches:
        if not (isinstance(item, tuple | list) and len(item) == 3 and isinstance(item[0], str) and item[0]):
            raise InputError(f"switch {item!r}: expected (override key, paper value, authors value)")
        key, paper, authors = item
        if key in seen or key == "protocol" or "=" in key:
            raise InputError(f"switch {key!r}: expected a distinct override key other than protocol")
        seen.add(key)
        if _same(paper, authors):
            equal.append(key)
        else:
            out.append((key, paper, authors))
    return out, equal


def plan(switches: Sequence[Switch]) -> list[Run]:
    """The configurations: the bases, then per switch (in the given order) authors + key=paper value and
    paper + key=authors value. `switches` as returned by :func:`check_switches`."""
    runs = [Run(base) for base in PROTOCOLS]
    for key, paper, authors in switches:
        runs += [Run("authors", key, paper), Run("paper", key, authors)]
    return runs


def _override_key(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~")


def sweep_overrides(run: Run, results_dir: str | Path, extra: Sequence[str], switches: Sequence[Switch]) -> list[str]:
    """The sweep's overrides for one configuration: DEFAULTS, results_dir, the run's, then `extra` (replacing a
    default of the same key). `extra` may not set the protocol or a switch (that would change every configuration
    of the ablation the same way, and the table could not identify them)."""
    keys = {key for key, _, _ in switches} | {"protocol", "results_dir"}
    for override in extra:
        if "=" not in override:
            raise InputError(f"override {override!r}: expected key=value")
        if _override_key(override) in keys:
            raise InputError(f"override {override!r}: the ablation sets {_override_key(override)} itself; use a "
                             "separate RESULTS_DIR for another base")
    merged = {**DEFAULTS, "results_dir": str(results_dir)}
    merged.update({_override_key(o): o.split("=", 1)[1] for o in run.overrides()})
    args = [f"{k}={v}" for k, v in merged.items() if k not in {_override_key(o) for o in extra}]
    return [*args, *extra]


def write_manifest(results_dir: str | Path, switches: Sequence[Switch], equal: Sequence[str],
                   extra: Sequence[str]) -> Path:
    """RESULTS_DIR/MANIFEST: the switches the table identifies configurations by (written atomically)."""
    path = Path(results_dir) / MANIFEST
    payload = {"switches": [list(s) for s in switches], "equal": list(equal), "extra": list(extra)}
    claims.write_atomic(path, json.dumps(payload, indent=1) + "\n")
    return path


def read_manifest(results_dir: str | Path) -> list[Switch]:
    """The switches of RESULTS_DIR/MANIFEST (InputError when it is missing or malformed)."""
    path = Path(results_dir) / MANIFEST
    try:
        payload = json.loads(path.read_text())
        switches = [tuple(s) for s in payload["switches"]]
    except FileNotFoundError:
        raise InputError(f"{path}: not found (experiments/ablation.sh writes it when it runs the ablation)") from None
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"{path}: unreadable ablation manifest ({err})") from None
    return check_switches(switches)[0]


# --- identifying the configurations -------------------------------------------------------------------------

_MISSING = object()


REGISTRIES = {"planners": "planner", "priors": "prior"}
"""Override keys ``planners.NAME.KEY`` / ``priors.NAME.KEY`` (the sweep's per-component settings; NAME ``all``: every
component that has KEY) → the config group whose node a trial records them in (``planner.KEY``)."""


def recorded_key(choices: dict[str, str], key: str) -> str | None:
    """The dotted setting under which a trial records override ``key``: ``planners.ipp.greedy_time`` →
    ``planner.greedy_time`` for an ipp trial, None for a trial of another planner (the setting is not its own);
    ``planners.all.max_range`` → ``planner.max_range`` for every trial; any other key as it is."""
    root, _, rest = key.partition(".")
    name, _, leaf = rest.partition(".")
    if root not in REGISTRIES or not leaf:
        return key
    group = REGISTRIES[root]
    return f"{group}.{leaf}" if name in ("all", choices.get(group)) else None


def recorded(flat: dict[str, str], choices: dict[str, str], key: str) -> object:
    """The value a trial recorded for an override key: a config-group choice (CHOICES column) or a leaf setting
    (decoded JSON; a ``planners.NAME.KEY`` key by :func:`recorded_key`); _MISSING when the trial has no such
    setting. InputError for a key that names a config node."""
    if key in load.CHOICES:
        return choices[key]
    key = recorded_key(choices, key)
    if key is None:
        return _MISSING
    if key in flat:
        return json.loads(flat[key])
    if any(k.startswith(f"{key}.") for k in flat):
        raise InputError(f"switch {key}: recorded as a config node ({key}.*), not a value; the table identifies "
                         f"switches of leaf settings and of the choices {', '.join(load.CHOICES)}")
    return _MISSING


def side(flat: dict[str, str], choices: dict[str, str], switch: Switch) -> str | None:
    """"paper" / "authors" (the recorded value equals that protocol's), "other", or None (not recorded)."""
    key, paper, authors = switch
    value = recorded(flat, choices, key)
    if value is _MISSING:
        return None
    return "paper" if _same(value, paper) else "authors" if _same(value, authors) else "other"


def expected(run: Run, switches: Sequence[Switch]) -> dict[str, str]:
    """The side of every switch in configuration `run`: the base's, the switched key the other protocol's."""
    other = {"authors": "paper", "paper": "authors"}[run.base]
    return {key: other if key == run.key else run.base for key, _, _ in switches}


def members(records: pd.DataFrame, metadata: pd.DataFrame, switches: Sequence[Switch],
            runs: Sequence[Run]) -> dict[str, set[str]]:
    """Stems of the trials of each configuration (by label): every switch the trial records has the
    configuration's value, and it records at least one."""
    meta = dict(zip(metadata["stem"], metadata["meta"], strict=True))
    trials = records.drop_duplicates("stem")
    out: dict[str, set[str]] = {run.label: set() for run in runs}
    wanted = {run.label: expected(run, switches) for run in runs}
    for _, trial in trials.iterrows():
        flat = load.settings(meta.get(trial["stem"], {}))
        choices = {c: trial[c] for c in load.CHOICES}
        sides = {key: side(flat, choices, (key, p, a)) for key, p, a in switches}
        known = {k: s for k, s in sides.items() if s is not None}
        if not known:
            continue
        for label, want in wanted.items():
            if all(want[k] == s for k, s in known.items()):
                out[label].add(trial["stem"])
    return out


# --- the table ----------------------------------------------------------------------------------------------


def _switched(diffs: pd.DataFrame, run: Run, stems: dict[str, set[str]], planner_of: pd.Series) -> pd.DataFrame:
    """``diffs`` of a switched configuration without the pairs whose two arms are the same trials as in its base
    (neither records the switch, e.g. coverage − random under an ipp-only setting): those rows equal the base's by
    construction and say nothing about the switch."""
    if run.key is None or not len(diffs):
        return diffs

    def trials(label: str, planner: str) -> set[str]:
        return {s for s in stems[label] if planner_of[s] == planner}

    same = {(a, b) for a, b in set(zip(diffs["planner"], diffs["baseline"], strict=True))
            if all(trials(run.label, p) == trials(run.base, p) for p in (a, b))}
    keep = [(a, b) not in same for a, b in zip(diffs["planner"], diffs["baseline"], strict=True)]
    return diffs[np.asarray(keep, dtype=bool)]


def _configured(records: pd.DataFrame, metadata: pd.DataFrame, switches: Sequence[Switch],
                times: Sequence[float]) -> tuple[list[Run], dict[str, set[str]], pd.DataFrame]:
    """The configurations (:func:`plan`), the stems of each (:func:`members`) and every trial's values at
    ``times`` (:func:`analysis.stats.trial_values`, stat "value"): what :func:`table` and :func:`effects` read."""
    runs = plan(switches)
    values = claims.at_requested(stats.trial_values(records, times, METRICS), times)
    return runs, members(records, metadata, switches, runs), values[values["stat"] == "value"]


def table(records: pd.DataFrame, metadata: pd.DataFrame, switches: Sequence[Switch],
          times: Sequence[float] = stats.DEFAULT_TIMES, level: float = 0.95) -> tuple[pd.DataFrame, list[str]]:
    """Per configuration and pair of planners (every pair, :func:`analysis.arms.pairs`), the paired planner −
    baseline differences of Tr(P) and RMSE at `times`.

    Returns (rows, notes): rows with label, base, key, value, the group keys (claims.KEYS), metric, t, n, mean,
    half, direction (−1/0/+1), base_direction (the same cell of the configuration's base; NaN without one) and
    changed (bool); notes: the records' :func:`analysis.load.notes`, then the configurations without trials.
    Raises InputError when a configuration's trials differ in settings beyond the switches (two ablations in one
    folder).
    """
    claims.check_level(level)
    runs, stems, values = _configured(records, metadata, switches, times)
    frames, notes = [], list(load.notes(records))  # skipped files and mixed provenance first
    planner_of = records.drop_duplicates("stem").set_index("stem")["planner"]
    for run in runs:
        sub = values[values["stem"].isin(stems[run.label])]
        diffs = claims.paired(sub, "planner", None, None, METRICS, level) if len(sub) else sub.iloc[:0]
        diffs = _switched(diffs, run, stems, planner_of)
        if not len(diffs):
            notes.append(f"{run.label}: no paired trials of two planners that the switch changes")
            continue
        context = diffs.groupby(["planner", "baseline", "metric", "t"]).size()
        if (context > 1).any():
            configs = sorted(set(zip(diffs["config"], diffs["baseline_config"], strict=True)))
            shown = "; ".join(f"{a!r} vs {b!r}" for a, b in configs[:3])
            raise InputError(f"{run.label}: its trials hold {len(configs)} settings beyond the switches ({shown}); "
                             "run each ablation into its own RESULTS_DIR")
        frames.append(diffs.assign(label=run.label, base=run.base, key=run.key or "",
                                   value="" if run.key is None else override_value(run.value)))
    if not frames:
        raise InputError("no configuration of the ablation has paired trials in the results")
    out = pd.concat(frames, ignore_index=True)
    out["direction"] = [claims.direction(m, h) for m, h in zip(out["mean"], out["half"], strict=True)]
    cell = ["planner", "baseline", "metric", "t"]
    bases = out[out["key"] == ""].set_index(["base", *cell])["direction"]
    out["base_direction"] = [bases.get((b, *c), np.nan)
                             for b, c in zip(out["base"], out[cell].itertuples(index=False), strict=True)]
    out["changed"] = out["base_direction"].notna() & (out["direction"] != out["base_direction"])
    cols = ["label", "base", "key", "value", *claims.KEYS, "metric", "t", "n", "mean", "half", "direction",
            "base_direction", "changed"]
    return out[cols], notes


def effects(records: pd.DataFrame, metadata: pd.DataFrame, switches: Sequence[Switch],
            times: Sequence[float] = stats.DEFAULT_TIMES, level: float = 0.95) -> pd.DataFrame:
    """The switch's own effect on each planner: its value under a switched configuration minus under the
    configuration's base, paired per (seed, trial) (the same field, start and noise streams under both), mean ± CI.
    A planner whose trials are the base's (the switch is not its setting) has no row: its effect is 0 by
    construction. Rows: label, base, key, value, planner, metric, t, n, mean, half, direction."""
    claims.check_level(level)
    runs, stems, values = _configured(records, metadata, switches, times)
    on, frames = ["scene", "field", "prior", "planner", "seed", "trial", "metric", "t"], []
    for run in runs[len(PROTOCOLS):]:
        mine, base = (values[values["stem"].isin(stems[label])] for label in (run.label, run.base))
        pairs = mine.merge(base, on=on, suffixes=("", "_base"))
        if pairs.duplicated(on).any():
            raise InputError(f"{run.label}: a trial pairs with several of its base; run each ablation into its own "
                             "RESULTS_DIR")
        pairs = pairs[pairs["stem"] != pairs["stem_base"]]  # one trial in both: not the switch's setting
        if len(pairs):
            diff = pairs.assign(value=pairs["value"] - pairs["value_base"], experiment="ablation", config=run.label)
            frames.append(stats.summarise(diff[[*on, "experiment", "config", "stat", "value"]], level)
                          .assign(label=run.label, base=run.base, key=run.key,
                                  value=override_value(run.value)))
    if not frames:
        return pd.DataFrame(columns=["label", "base", "key", "value", "planner", "metric", "t", "n", "mean", "half",
                                     "direction"])
    out = pd.concat(frames, ignore_index=True)
    out["direction"] = [claims.direction(m, h) for m, h in zip(out["mean"], out["half"], strict=True)]
    return out[["label", "base", "key", "value", "planner", "metric", "t", "n", "mean", "half", "direction"]]


def effects_markdown(rows: pd.DataFrame, level: float) -> str:
    """:func:`effects` as Markdown: one row per switched configuration and planner, a column per metric and time."""
    cols = [(m, t) for m in METRICS for t in sorted(rows.loc[rows["metric"] == m, "t"].unique())]
    head = ["configuration", "planner", "n", *(column(m, t) for m, t in cols)]
    lines = [f"switched − base per trial (paired by seed and trial), mean ± {level:.0%} CI half-width; < the switch "
             "lowers the planner's value, > raises it, ≈ the CI includes 0.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label in dict.fromkeys(rows["label"]):
        part = rows[rows["label"] == label]
        for planner in arms.order(part["planner"].unique(), "planner"):
            cells = part[part["planner"] == planner].set_index(["metric", "t"])
            row = [label, planner, "/".join(map(str, sorted(set(cells["n"])))),
                   *(_cell(*cells.loc[(m, t), ["mean", "half", "direction"]]) if (m, t) in cells.index else "–"
                     for m, t in cols)]
            lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def _cell(mean: float, half: float, direction: int) -> str:
    if not np.isfinite(mean):
        return "–"
    return f"{claims.delta(mean, half).removeprefix('Δ = ')} {MARKS[direction]}"


def column(metric: str, t: float) -> str:
    """A table column's label: ``ΔTr(P) @30 s``."""
    return f"Δ{stats.METRIC_LABELS.get(metric, metric)} @{t:g} s"


def _pairs(rows: pd.DataFrame) -> list[tuple[str, str]]:
    """The (planner, baseline) pairs of ``rows`` in comparison order (:func:`analysis.arms.rank`)."""
    found = set(zip(rows["planner"], rows["baseline"], strict=True))
    return sorted(found, key=lambda p: (arms.rank(p[0], "planner"), arms.rank(p[1], "planner")))


def markdown(rows: pd.DataFrame, level: float, notes: Sequence[str] = ()) -> str:
    """The table as Markdown: one row per configuration and pair of planners (bases first), a column per metric and
    time, n, and the cells whose direction differs from the base's."""
    order = list(dict.fromkeys(rows["label"]))
    cols = [(m, t) for m in METRICS for t in sorted(rows.loc[rows["metric"] == m, "t"].unique())]
    head = ["configuration", "pair", "n", *(column(m, t) for m, t in cols), "direction differs from the base"]
    lines = [f"a − b per trial (paired by seed and trial), mean ± {level:.0%} CI half-width (Student t, n − 1 dof); "
             "< CI below 0 (a lower: better), > above, ≈ includes 0.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label in order:
        part = rows[rows["label"] == label]
        for planner, baseline in _pairs(part):
            cells = part[(part["planner"] == planner) & (part["baseline"] == baseline)].set_index(["metric", "t"])
            n = sorted(set(cells["n"]))
            changed = []
            for (m, t), r in cells.iterrows():
                if r["changed"]:
                    before = MARKS[int(r["base_direction"])]
                    changed.append(f"{column(m, t).removeprefix('Δ')}: {before} → {MARKS[int(r['direction'])]}")
            if part["key"].iloc[0] == "":
                note = "(base)"
            elif cells["base_direction"].isna().all():
                note = "no base"
            else:
                note = "; ".join(changed) or "none"
            row = [label, f"{planner} − {baseline}", "/".join(map(str, n)),
                   *(_cell(*cells.loc[(m, t), ["mean", "half", "direction"]]) if (m, t) in cells.index else "–"
                     for m, t in cols), note]
            lines.append("| " + " | ".join(row) + " |")
    lines += ["", *(f"note: {n}" for n in notes)]
    return "\n".join(lines).rstrip() + "\n"


# --- CLI ----------------------------------------------------------------------------------------------------


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    p = cli.Parser(prog=cli.prog("ablation"), description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    t = sub.add_parser("table", help="the ablation table of RESULTS_DIR")
    t.add_argument("results_dir", type=Path)
    t.add_argument("--out", type=Path, default=None, help="also write the table to this Markdown file")
    t.add_argument("--level", type=float, default=0.95, help="confidence level (default 0.95)")
    t.add_argument("--times", type=float, nargs="+", default=list(stats.DEFAULT_TIMES),
                   help="times in s (default 30 60 120); times beyond the budget are skipped")
    args = p.parse_args(argv)
    claims.check_level(args.level)
    if not all(math.isfinite(t) and t >= 0 for t in args.times):
        raise InputError(f"--times {args.times}: expected times >= 0 in s")
    return args


@cli.command
def main(argv: Sequence[str] | None = None) -> int:
    """`python -m analysis.ablation table RESULTS_DIR [--out FILE.md]`: exit 0 when it ran, 2 on bad input."""
    args = parse_args(argv)
    records = load.load_results(args.results_dir)
    switches = read_manifest(args.results_dir)
    rows, notes = table(records, load.load_metadata(args.results_dir), switches, args.times, args.level)
    text = markdown(rows, args.level, notes)
    print(text, end="")
    if args.out is not None:
        return claims.write_output("--out", args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
