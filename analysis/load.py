"""Read a sweep's RESULTS_DIR into one records table: trial records, per-trial metadata and settings labels.

The folder's files are :mod:`analysis.files`' (trial files, metadata, aux files of a trial); a trial's settings and
pair keys :mod:`analysis.settings`' (both importable from here, as they always were).

No silent mixing: trials are grouped by their config-group choices (:data:`CHOICES`) *and* their settings
(:func:`analysis.settings.trial_settings`: the recorded config without the trial's identity and where it wrote,
and the code version). Trials of equal choices but different settings (a sweep rerun into the same folder with
``budget=60``) are separate groups, labelled in column ``config`` by the settings that differ (``budget=60`` /
``budget=120``; "" when a group's choices have a single setting). :func:`load_results` stops with
:class:`MixingError` when one group holds the same (seed, trial) twice, and warns (:func:`notes`) about skipped
files, several code versions, mixed numeric environments or packages, and fallbacks.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from .files import (  # noqa: F401  (re-exported: analysis.load is where callers have always found them)
    META_KEY,
    AuxFiles,
    Mesh,
    NoResultsError,
    _hidden,
    aux_files,
    broken_lines,
    read_maps,
    read_metadata,
    read_path,
    read_scene,
    scene_file,
    trial_files,
)
from .settings import (  # noqa: F401  (re-exported)
    ARM_COLUMN,
    ARM_NODES,
    CODE_KEY,
    NOT_SETTINGS_KEY,
    PAIR_DIMENSIONS,
    UNKNOWN_VERSION,
    _arm_settings,
    _digest,
    _loose,
    _show,
    _without,
    arms_agree,
    not_settings,
    setting_labels,
    settings,
    trial_settings,
)

CHOICES = ["experiment", "scene", "field", "prior", "planner"]
"""The config-group choices recorded as columns of every trial."""

GROUP = [*CHOICES, "config"]
"""Columns that identify a group of trials that differ only by seed/trial (one curve in a figure): the choices
and the label of their settings (see the module docstring)."""

STR_COLUMNS = ["experiment", "scene", "field", "prior", "planner", "config_hash", "code_version", "setting",
               "numeric_env_id", *(f"pair_{d}" for d in PAIR_DIMENSIONS)]

INT_COLUMNS = ["trial", "seed", "n_seen", "replan"]

FLOAT_COLUMNS = ["t", "trace", "rmse", "nll", "x", "y", "z", "yaw", "observed_fraction", "path_length", "clearance",
                 "plan_s", "fallbacks"]

REQUIRED = [*CHOICES, "trial", "seed", "t", "trace", "rmse"]

META_FIELDS = ["config_hash", "code_version", "git_sha", "status", "wall_s", "budget", "fallbacks",
               "prior_min_eigenvalue", "prior_correction", "numeric_env_id"]

UNRECORDED = "unrecorded"  # numeric_env_id / a package version of a trial recorded before the sweep wrote one

PACKAGES_KEY = "versions"  # metadata: {package: version} of the packages that change results (ipp.sweep.PACKAGES)

class MixingError(ValueError):
    """The records cannot be grouped without mixing trials (the same trial twice in one group)."""

def plain_dtypes(df: pd.DataFrame) -> pd.DataFrame:
    """Cast known columns to plain dtypes: str, int64 (when no value is missing), float64; no categoricals."""
    df = df.copy()
    for col in df.columns:
        if isinstance(df[col].dtype, pd.CategoricalDtype):
            df[col] = df[col].astype(df[col].cat.categories.dtype)
    for col in STR_COLUMNS:
        if col in df:
            df[col] = df[col].astype(str)
    for col in INT_COLUMNS:
        if col in df and not df[col].isna().any():
            df[col] = df[col].astype("int64")
    for col in FLOAT_COLUMNS:
        if col in df:
            df[col] = df[col].astype("float64")
    return df

def _read(path: Path) -> tuple[pd.DataFrame, dict[str, str]]:
    df = plain_dtypes(pq.read_table(path).to_pandas())
    missing = [c for c in REQUIRED if c not in df]
    if missing:
        raise ValueError(f"{path.name}: missing columns {missing}")
    meta = read_metadata(path)
    flat = trial_settings(meta)
    budget, fallbacks = meta.get("budget"), meta.get("fallbacks")
    df["stem"] = path.stem
    df["budget"] = float(budget) if budget is not None else np.nan
    df["code_version"] = str(meta.get("code_version") or UNKNOWN_VERSION)
    df["fallbacks"] = float(fallbacks) if fallbacks is not None else np.nan
    df["setting"] = _digest(flat)
    for dimension in PAIR_DIMENSIONS:
        df[f"pair_{dimension}"] = _digest(_without(flat, *_loose(dimension)))
    df[ARM_COLUMN] = _arm_settings(flat)
    df["numeric_env_id"] = str(meta.get("numeric_env_id") or UNRECORDED)
    df["packages"] = json.dumps(meta.get(PACKAGES_KEY) or {}, sort_keys=True)
    # A stable sort keeps the writer's order among equal times: "last record with t <= g" stays well defined.
    return plain_dtypes(df.sort_values("t", kind="stable").reset_index(drop=True)), flat

def read_trial(path: str | Path) -> pd.DataFrame:
    """One trial's records (R rows, one per image) sorted by t, with added per-trial columns from its metadata:
    `stem` (str), `budget` (float64 flight budget in s, NaN when absent), `code_version` (str, "unknown" when
    absent), `fallbacks` (float64 count of planner fallbacks, NaN when not recorded), `setting` (str, hash of
    :func:`settings`), `pair_<dimension>` per PAIR_DIMENSIONS (hash of the settings without what it varies),
    ARM_COLUMN (:func:`arms_agree`), `numeric_env_id` (str, "unrecorded" when absent) and `packages` (JSON of the
    recorded package versions, "{}" when absent)."""
    return _read(Path(path))[0]

def _name(key: tuple) -> str:
    """A group's GROUP tuple for messages: "paper · tank · heat · mgp · ipp [budget=60]"."""
    *choices, config = key
    return " · ".join(map(str, choices)) + (f" [{config}]" if config else "")

def label_configs(records: pd.DataFrame, flats: dict[str, dict[str, str]]) -> pd.DataFrame:
    """`records` with column `config`: per set of CHOICES, the :func:`setting_labels` of its distinct `setting`s
    (`flats` maps a setting hash to its flattened settings). Raises MixingError when one group (GROUP) holds the
    same (seed, trial) in two trial files."""
    records = records.copy()
    records["config"] = ""
    for _, group in records.groupby(CHOICES, sort=True):
        hashes = sorted(group["setting"].unique())
        labels = dict(zip(hashes, setting_labels([flats[h] for h in hashes]), strict=True))
        records.loc[group.index, "config"] = group["setting"].map(labels)
    records["config"] = records["config"].astype(str)
    trials = records.drop_duplicates("stem")
    identity = [*GROUP, "seed", "trial"]
    repeated = trials[trials.duplicated(identity, keep=False)]
    if len(repeated):
        first = repeated.sort_values("stem").iloc[0]
        same = repeated[(repeated[identity] == first[identity]).all(axis=1)]
        raise MixingError(f"{len(repeated)} trial files repeat a trial of one configuration, e.g. seed {first['seed']} "
                          f"trial {first['trial']} of {_name(tuple(first[GROUP]))} in {', '.join(same['stem'])}; "
                          "keep one file per trial (or use separate results folders)")
    return records

def _mixed(trials: pd.DataFrame) -> list[str]:
    """What a set of trials (one row each) mixes beyond code versions: "numeric environments A (n), B (m)" and
    "<package> x (n), y (m)" for each package recorded with several versions; [] when nothing is mixed."""
    out = []
    envs = trials["numeric_env_id"].value_counts().sort_index() if "numeric_env_id" in trials else pd.Series()
    if len(envs) > 1:
        out.append("numeric environments " + ", ".join(f"{env} ({n})" for env, n in envs.items()))
    if "packages" in trials:
        recorded = [json.loads(p) for p in trials["packages"]]
        for name in sorted({k for r in recorded for k in r}):
            versions = pd.Series([str(r.get(name, UNRECORDED)) for r in recorded]).value_counts().sort_index()
            if len(versions) > 1:
                out.append(f"{name} " + ", ".join(f"{v} ({n})" for v, n in versions.items()))
    return out

COMPARED = ["experiment", "scene", "field"]
"""Columns fixed within every comparison of groups (the figures, the paired claims): a provenance mix across the
groups of one such set is flagged too, since it is there even when each group is uniform (ipp on one machine,
coverage on another)."""

def group_warnings(records: pd.DataFrame) -> list[str]:
    """One line per set of choices (CHOICES) whose trials come from several code versions (:func:`trial_settings`
    keeps them in separate groups); per group, then per compared set
    of groups (:data:`COMPARED`) whose trials mix numeric environments (``numeric_env_id``) or package versions,
    naming the differing values (trial counts in brackets); then one per group with a trial that fell back
    (planner fallbacks > 0)."""
    trials = records.drop_duplicates("stem")
    lines = []
    for key, group in trials.groupby(CHOICES, sort=True):
        versions = group["code_version"].value_counts().sort_index()
        if len(versions) > 1:
            counts = ", ".join(f"{version[:12]}: {n}" for version, n in versions.items())
            lines.append(f"{_name((*key, ''))}: {len(group)} trials from {len(versions)} code versions ({counts}), "
                         "kept apart (groups labelled code_version=...); rerunning the sweep with rerun_stale=true "
                         "brings them to the current one")
    for key, group in trials.groupby(GROUP, sort=True):
        if mixed := _mixed(group):
            lines.append(f"{_name(key)}: its {len(group)} trials mix {'; '.join(mixed)}: its statistics pool "
                         "results that may differ in the last bits (and in near-tie decisions)")
    for key, group in trials.groupby(COMPARED, sort=True):
        if mixed := _mixed(group):
            lines.append(f"{' · '.join(map(str, key))}: the groups compared here mix {'; '.join(mixed)}: "
                         "their differences include the environments'")
    for key, group in trials.groupby(GROUP, sort=True):
        fell = group[group["fallbacks"] > 0]
        if len(fell):
            lines.append(f"{_name(key)}: {int(fell['fallbacks'].sum())} planner fallbacks in {len(fell)} of "
                         f"{len(group)} trials (see planner_notes in their metadata)")
    return lines

def _warn(msg: str, kind: str = "note") -> None:
    print(f"{kind}: {msg}", file=sys.stderr)

UNREADABLE = (OSError, ValueError, TypeError, pa.ArrowException)
"""What reading a damaged or foreign trial file raises (truncated Parquet, bad JSON metadata, missing columns):
that file is skipped and counted; anything else (a bug, a missing module) stops the load."""

@dataclass(frozen=True)
class Skipped:
    """A trial file :func:`load_results` could not read: its path relative to the results dir, the error, and
    the hash of its settings (``setting``) when its metadata could still be read, else None."""

    file: str
    error: str
    setting: str | None

    @property
    def folder(self) -> str:
        return str(Path(self.file).parent)

def _skipped(path: Path, root: Path, err: Exception) -> Skipped:
    try:
        setting = _digest(trial_settings(read_metadata(path)))
    except UNREADABLE:  # the metadata is as unreadable as the rest: the file counts for its folder only
        setting = None
    return Skipped(str(path.relative_to(root)), f"{type(err).__name__}: {err}", setting)

def skipped_lines(records: pd.DataFrame) -> list[str]:
    """Lines for every output saying how many trial files :func:`load_results` skipped as unreadable: one per
    folder, with the groups the files belong to where their metadata named their settings ([] when none)."""
    skipped: list[Skipped] = records.attrs.get("skipped", [])
    groups = records.drop_duplicates("setting").groupby("setting")[GROUP].apply(
        lambda g: ", ".join(_name(tuple(r)) for r in g.itertuples(index=False))) if len(records) else {}
    lines = []
    for folder in sorted({s.folder for s in skipped}):
        mine = [s for s in skipped if s.folder == folder]
        where = pd.Series([groups.get(s.setting, "a configuration with no readable trial") if s.setting else
                           "metadata unreadable" for s in mine]).value_counts().sort_index()
        lines.append(f"skipped {len(mine)} unreadable trial file(s) in {folder}/ (not in any statistic): "
                     + "; ".join(f"{where_}: {n}" for where_, n in where.items()))
    return lines

def notes(records: pd.DataFrame) -> list[str]:
    """What every output of a load_results table shows above its numbers: :func:`skipped_lines`, then the
    :func:`group_warnings` (mixed code versions, numeric environments, packages; fallbacks)."""
    return [*skipped_lines(records), *records.attrs.get("warnings", [])]

def load_results(results_dir: str | Path) -> pd.DataFrame:
    """All trials' records as one table (sum of R over trials rows): the sweep's columns, the per-trial columns of
    :func:`read_trial` and `config`, the label of the trial's settings within its choices (:func:`label_configs`).

    Unreadable files are skipped with a note on stderr and listed in ``attrs["skipped"]`` (:class:`Skipped`);
    :func:`group_warnings` go to stderr ("warning: ...") and ``attrs["warnings"]``; :func:`notes` has both as lines.
    Raises NoResultsError when nothing is readable, MixingError when a group holds a trial twice.
    """
    root = Path(results_dir)
    frames, flats, skipped = [], {}, []
    for path in trial_files(root):
        try:
            frame, flat = _read(path)
        except UNREADABLE as err:  # one bad file must not hide the others; counted in every output (notes)
            _warn(f"skipping {path.name}: {err}")
            skipped.append(_skipped(path, root, err))
            continue
        if len(frame):
            frames.append(frame)
            flats[frame["setting"].iloc[0]] = flat
    if not frames:
        raise NoResultsError(f"no trial Parquet files with records in {results_dir}"
                             + (f" ({len(skipped)} unreadable)" if skipped else ""))
    df = pd.concat(frames, ignore_index=True)
    dupes = df.drop_duplicates("stem")["stem"].duplicated()
    if dupes.any():
        _warn("several trial files share a stem; aux lookup by stem is ambiguous")
    bare = [h for h, flat in flats.items() if set(flat) == {"config_hash", CODE_KEY}]
    if bare:
        _warn(f"{df.loc[df['setting'].isin(bare), 'stem'].nunique()} trials record no config: grouped by their "
              "config_hash, never paired", "warning")
    df = label_configs(df, flats)
    warnings = group_warnings(df)
    for line in warnings:
        _warn(line, "warning")
    df.attrs = {"skipped": skipped, "warnings": warnings}
    return df

def load_metadata(results_dir: str | Path) -> pd.DataFrame:
    """One row per trial file: `stem`, `file` and the scalar metadata fields META_FIELDS (NaN where absent);
    the full dict is in column `meta`."""
    rows = []
    for path in trial_files(results_dir):
        try:
            meta = read_metadata(path)
        except Exception as err:
            _warn(f"skipping metadata of {path.name}: {err}")
            continue
        row = {"stem": path.stem, "file": str(path)}
        row.update({k: meta.get(k, np.nan) for k in META_FIELDS})
        row["meta"] = meta
        rows.append(row)
    return pd.DataFrame(rows, columns=["stem", "file", *META_FIELDS, "meta"])

def failed_trials(results_dir: str | Path) -> list[dict]:
    """The JSON records of `_failed/*.json` (failed trials), each with an added "stem" key."""
    out = []
    for path in sorted((Path(results_dir) / "_failed").glob("*.json")):
        try:
            rec = json.loads(path.read_text())
        except (OSError, ValueError):
            rec = {"status": "failed", "traceback": "(unreadable)"}
        out.append({"stem": path.stem, **rec})
    return out
