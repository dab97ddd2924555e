"""Read a sweep's RESULTS_DIR: trial records, per-trial metadata and the aux files of a trial.

Layout (written by `python -m ipp.sweep`):

    RESULTS_DIR/<stem>.parquet             one row per camera image of one trial; schema metadata b"ipp" (JSON)
    RESULTS_DIR/_aux/<stem>.maps.parquet   per facet: truth, mean_/var_ start/middle/end; metadata times, scene_key
    RESULTS_DIR/_aux/<stem>.path.parquet   flown trajectory every 0.5 s: t, x, y, z, yaw, uav
    RESULTS_DIR/_aux/scene-<key>.parquet   mesh, one row per facet: corners x0..z2, mapped; metadata name
                                           (<key> may be a prefix of the maps' scene_key)
    RESULTS_DIR/_failed/<stem>.json        failed trials

Like pyarrow's dataset reader, files and folders whose names start with "_" or "." are not trial files.

No silent mixing: trials are grouped by their config-group choices (:data:`CHOICES`) *and* their settings, the
resolved configuration recorded in each trial's metadata (``config``) without the trial's identity (seed,
trial) and where things were written (its ``not_settings``), and the code version that ran it
(:func:`trial_settings`). Trials of equal choices but different settings (a sweep rerun into the same folder with
``budget=60``) are separate groups, labelled in column ``config`` by the settings that differ (``budget=60`` /
``budget=120``; "" when a group's choices have a single setting). :func:`load_results` stops with
:class:`MixingError` when one group holds the same (seed, trial) twice, and warns (:func:`notes`) about skipped
files, several code versions, mixed numeric environments or packages, and fallbacks.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

CHOICES = ["experiment", "scene", "field", "prior", "planner"]
"""The config-group choices recorded as columns of every trial."""
GROUP = [*CHOICES, "config"]
"""Columns that identify a group of trials that differ only by seed/trial (one curve in a figure): the choices
and the label of their settings (see the module docstring)."""
NOT_SETTINGS_KEY = "not_settings"
"""Metadata key of the top-level config keys that are not settings (which trial, where, how to run it, and the
seed, which with the trial index identifies a trial's random draws): the sweep records its ``ipp.sweep.NOT_SETTINGS``
in every trial; files written before that fall back to the installed ``ipp.sweep.NOT_SETTINGS``."""
ARM_NODES = ("options",)
"""Top-level config nodes whose leaves a trial records only when its own option reads them (ipp.sweep.OPTIONS: ipp
records ``options.greedy_time``, coverage ``options.viewpoints``): pairs compare them where both trials record them."""
PAIR_DIMENSIONS = {"planner": ("planner",), "prior": ("prior",), "fleet": ("fleet.size", "budget"),
                   "learn": ("prior.learn",)}
"""What a paired comparison varies → the settings it lets differ. Column ``pair_<dimension>`` hashes a trial's
settings without those keys (:func:`_loose`): two trials may pair only when it is equal. For a config group
(planner, prior) the hash also leaves out :data:`ARM_NODES`, and :func:`arms_agree` then compares the leaves of
that group and of ARM_NODES that both trials record (``options.max_range``: ipp at 12 m never pairs with random at
16 m)."""
ARM_COLUMN = "arm_settings"
"""Per-trial column: canonical JSON of the trial's settings under the pairing groups and :data:`ARM_NODES`."""

STR_COLUMNS = ["experiment", "scene", "field", "prior", "planner", "config_hash", "code_version", "setting",
               "numeric_env_id", *(f"pair_{d}" for d in PAIR_DIMENSIONS)]
INT_COLUMNS = ["trial", "seed", "n_seen", "replan"]
FLOAT_COLUMNS = ["t", "trace", "rmse", "nll", "x", "y", "z", "yaw", "observed_fraction", "path_length", "clearance",
                 "plan_s", "fallbacks"]
REQUIRED = [*CHOICES, "trial", "seed", "t", "trace", "rmse"]

META_KEY = b"ipp"
META_FIELDS = ["config_hash", "code_version", "git_sha", "status", "wall_s", "budget", "fallbacks",
               "prior_min_eigenvalue", "prior_correction", "numeric_env_id"]
UNKNOWN_VERSION = "unknown"  # code_version of a trial recorded before the sweep wrote one
UNRECORDED = "unrecorded"  # numeric_env_id / a package version of a trial recorded before the sweep wrote one
PACKAGES_KEY = "versions"  # metadata: {package: version} of the packages that change results (ipp.sweep.PACKAGES)


class MixingError(ValueError):
    """The records cannot be grouped without mixing trials (the same trial twice in one group)."""


class NoResultsError(FileNotFoundError):
    """The results directory is missing or holds no readable trial Parquet file."""


@dataclass(frozen=True)
class AuxFiles:
    """Paths of one trial's aux files; None where the file does not exist."""

    maps: Path | None
    path: Path | None
    scene: Path | None

    def missing(self) -> list[str]:
        """Names of the aux files that are missing ("maps", "path", "scene")."""
        return [name for name in ("maps", "path", "scene") if getattr(self, name) is None]


@dataclass(frozen=True)
class Mesh:
    """A scene mesh from `_aux/scene-<key>.parquet`.

    facet: (F,) int64 facet ids (sorted); triangles: (F, 3, 3) corners in m; mapped: (F,) bool; name: scene name.
    """

    facet: np.ndarray
    triangles: np.ndarray
    mapped: np.ndarray
    name: str


def _hidden(path: Path, root: Path) -> bool:
    return any(part.startswith(("_", ".")) for part in path.relative_to(root).parts)


def trial_files(results_dir: str | Path) -> list[Path]:
    """Sorted trial Parquet files under `results_dir`, skipping `_`/`.`-prefixed files and folders."""
    root = Path(results_dir)
    if not root.is_dir():
        raise NoResultsError(f"results directory not found: {root}")
    return sorted(p for p in root.rglob("*.parquet") if p.is_file() and not _hidden(p, root))


def read_metadata(path: str | Path) -> dict:
    """The JSON dict under schema metadata key b"ipp" of a Parquet file ({} when absent)."""
    meta = pq.read_schema(path).metadata or {}
    raw = meta.get(META_KEY)
    return json.loads(raw) if raw else {}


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


def not_settings(meta: dict) -> tuple[str, ...]:
    """The top-level config keys of a trial that are not settings: its metadata's ``not_settings`` list; for a
    file written before the sweep recorded it, the installed ``ipp.sweep.NOT_SETTINGS`` (imported only then:
    analysis reads records, and imports ipp for nothing else)."""
    recorded = meta.get(NOT_SETTINGS_KEY)
    if recorded is None:
        from ipp.sweep import NOT_SETTINGS  # old files only; never at import time

        return tuple(NOT_SETTINGS)
    if not (isinstance(recorded, list) and all(isinstance(k, str) for k in recorded)):
        raise ValueError(f"metadata {NOT_SETTINGS_KEY}={recorded!r}, expected a list of config keys")
    return tuple(recorded)


def settings(meta: dict) -> dict[str, str]:
    """A trial's settings: its recorded resolved ``config`` flattened to dotted keys → canonical JSON of the value,
    without the keys that are not settings (:func:`not_settings`). A trial without a recorded config falls back
    to ``{"config_hash": ...}``."""
    config = meta.get("config")
    if not isinstance(config, dict):
        return {"config_hash": json.dumps(str(meta.get("config_hash", "")))}
    excluded = not_settings(meta)
    flat: dict[str, str] = {}

    def walk(node, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            flat[prefix[:-1]] = json.dumps(node, sort_keys=True, default=str)

    for key, value in config.items():
        if key not in excluded:
            walk(value, f"{key}.")
    return flat


CODE_KEY = "code_version"
"""The pseudo-setting of :func:`trial_settings`: the first 12 hex digits of the code that ran the trial."""


def trial_settings(meta: dict) -> dict[str, str]:
    """What groups and pairs a trial: its :func:`settings` and :data:`CODE_KEY`, so that trials of two code versions
    are never pooled into one curve, row or claim, nor paired across versions (their groups are labelled
    ``code_version=...``)."""
    version = str(meta.get("code_version") or UNKNOWN_VERSION)
    return {**settings(meta), CODE_KEY: json.dumps(version[:12])}


def _digest(flat: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:16]


def _under(key: str, prefixes: tuple[str, ...]) -> bool:
    return any(key == p or key.startswith(f"{p}.") for p in prefixes)


def _without(flat: dict[str, str], *keys: str) -> dict[str, str]:
    """``flat`` without the keys equal to or under any of ``keys`` (dotted: "planner" drops "planner._target_")."""
    return {k: v for k, v in flat.items() if not _under(k, keys)}


def _is_group(dimension: str) -> bool:
    """Whether a PAIR_DIMENSIONS entry compares options of a config group (planner, prior), not leaf settings."""
    return PAIR_DIMENSIONS[dimension] == (dimension,)


def _loose(dimension: str) -> tuple[str, ...]:
    """The keys ``pair_<dimension>`` leaves out: what the comparison varies, and for a config group also
    :data:`ARM_NODES` (compared by :func:`arms_agree` where both arms record them)."""
    return (*PAIR_DIMENSIONS[dimension], *(ARM_NODES if _is_group(dimension) else ()))


def _arm_settings(flat: dict[str, str]) -> str:
    """:data:`ARM_COLUMN` of a trial: its settings under the config groups of PAIR_DIMENSIONS and ARM_NODES."""
    loose = tuple(key for d in PAIR_DIMENSIONS if _is_group(d) for key in _loose(d))
    return json.dumps({k: v for k, v in flat.items() if _under(k, loose)}, sort_keys=True)


def arms_agree(a: str, b: str, dimension: str) -> bool:
    """Whether two trials' :data:`ARM_COLUMN` values allow pairing them across ``dimension`` (their ``pair_``
    hashes being equal): every leaf of the dimension's keys and of :data:`ARM_NODES` that both record is equal,
    except the dimension's ``_target_`` (what differs: ipp vs random). A leaf only one records is that arm's own."""
    if not _is_group(dimension):
        raise ValueError(f"dimension={dimension!r}: arms_agree compares config groups "
                         f"({', '.join(d for d in PAIR_DIMENSIONS if _is_group(d))})")
    left, right = json.loads(a), json.loads(b)
    return all(left[k] == right[k] for k in left.keys() & right.keys()
               if _under(k, _loose(dimension)) and k != f"{dimension}._target_")


def _show(value: str | None) -> str:
    """A setting's value as a user would type it: 60 for 60.0, true, null, plain strings; "unset" if absent."""
    if value is None:
        return "unset"
    plain = json.loads(value)
    if isinstance(plain, bool) or plain is None:
        return json.dumps(plain)
    if isinstance(plain, float):
        return f"{plain:g}"
    return plain if isinstance(plain, str) else json.dumps(plain, separators=(",", ":"))


def setting_labels(flats: list[dict[str, str]]) -> list[str]:
    """Labels of the distinct settings of one set of choices: "key=value, ..." over the dotted keys whose values
    differ among them, sorted by key; [""] for a single setting. Values are shown as typed (60 for 60.0) unless
    that would make two labels equal (then as recorded)."""
    if len(flats) < 2:
        return [""] * len(flats)
    keys = sorted({k for flat in flats for k in flat if len({f.get(k) for f in flats}) > 1})
    labels = [", ".join(f"{k}={_show(flat.get(k))}" for k in keys) for flat in flats]
    if len(set(labels)) < len(labels):
        labels = [", ".join(f"{k}={flat.get(k, 'unset')}" for k in keys) for flat in flats]
    return labels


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


def _aux_dir(results_dir: str | Path, stem: str) -> Path:
    root = Path(results_dir)
    # Trial files normally sit at the top level; a nested one keeps its _aux/ beside it.
    if (root / f"{stem}.parquet").is_file():
        return root / "_aux"
    for path in root.rglob(f"{stem}.parquet"):
        if path.is_file() and not _hidden(path, root):
            return path.parent / "_aux"
    return root / "_aux"


def _existing(path: Path) -> Path | None:
    return path if path.is_file() else None


def scene_file(aux_dir: str | Path, scene_key: str) -> Path | None:
    """The mesh file of `scene_key` in `aux_dir`: `scene-<key>.parquet`, else one whose name is a prefix of the key
    (the sweep shortens the key in the file name), else one whose metadata "scene_key" equals it; None if absent."""
    aux = Path(aux_dir)
    exact = aux / f"scene-{scene_key}.parquet"
    if exact.is_file():
        return exact
    candidates = sorted(aux.glob("scene-*.parquet"))
    for path in candidates:
        short = path.stem.removeprefix("scene-")
        if short and scene_key.startswith(short):
            return path
    for path in candidates:
        if read_metadata(path).get("scene_key") == scene_key:
            return path
    return None


def aux_files(results_dir: str | Path, stem: str) -> AuxFiles:
    """Locate a trial's maps, path and scene-mesh files. The scene key comes from the maps' metadata."""
    aux = _aux_dir(results_dir, stem)
    maps = _existing(aux / f"{stem}.maps.parquet")
    path = _existing(aux / f"{stem}.path.parquet")
    key = read_metadata(maps).get("scene_key") if maps is not None else None
    return AuxFiles(maps=maps, path=path, scene=scene_file(aux, str(key)) if key else None)


def read_maps(path: str | Path) -> tuple[pd.DataFrame, dict[str, float]]:
    """Per-facet maps (F rows: facet, truth, mean_/var_ start/middle/end) and their times {"start": t0, ...}."""
    df = pq.read_table(path).to_pandas()
    df["facet"] = df["facet"].astype("int64")
    times = {k: float(v) for k, v in read_metadata(path).get("times", {}).items()}
    return df.sort_values("facet").reset_index(drop=True), times


def read_path(path: str | Path) -> pd.DataFrame:
    """The flown trajectory (P rows: t, x, y, z, yaw as float64, uav as int) sorted by (uav, t); files written
    before fleets have no ``uav`` column and read as UAV 0."""
    df = pq.read_table(path).to_pandas()
    uav = df.pop("uav").astype("int64") if "uav" in df else 0
    return df.astype("float64").assign(uav=uav).sort_values(["uav", "t"]).reset_index(drop=True)


def broken_lines(path: pd.DataFrame) -> pd.DataFrame:
    """``path`` (from :func:`read_path`) with a NaN row between UAVs, so one line trace (matplotlib or plotly)
    draws each UAV's flight without joining the end of one to the start of the next."""
    parts = [group for _, group in path.groupby("uav", sort=True)]
    gap = pd.DataFrame({column: [np.nan] for column in path.columns})
    return pd.concat([piece for part in parts for piece in (gap, part)][1:], ignore_index=True)


def read_scene(path: str | Path) -> Mesh:
    """The mesh of `_aux/scene-<key>.parquet` as a Mesh (triangles (F, 3, 3), facets sorted by id)."""
    df = pq.read_table(path).to_pandas().sort_values("facet")
    cols = [f"{a}{i}" for i in range(3) for a in "xyz"]
    tri = df[cols].to_numpy(dtype="float64").reshape(-1, 3, 3)
    mapped = df["mapped"].to_numpy(dtype=bool) if "mapped" in df else np.ones(len(df), dtype=bool)
    name = read_metadata(path).get("name", Path(path).stem)
    return Mesh(facet=df["facet"].to_numpy(dtype="int64"), triangles=tri, mapped=mapped, name=str(name))
