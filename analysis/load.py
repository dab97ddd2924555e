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
trial) and where things were written (:data:`NOT_SETTINGS`). Trials of equal choices but different settings
(a sweep rerun into the same folder with ``budget=60``) are separate groups, labelled in column ``config`` by
the settings that differ (``budget=60`` / ``budget=120``; "" when a group's choices have a single setting).
:func:`load_results` stops with :class:`MixingError` when one group holds the same (seed, trial) twice, and
warns (stderr, one line per group) when a group mixes code versions or any of its trials fell back.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

CHOICES = ["experiment", "scene", "field", "prior", "planner"]
"""The config-group choices recorded as columns of every trial."""
GROUP = [*CHOICES, "config"]
"""Columns that identify a group of trials that differ only by seed/trial (one curve in a figure): the choices
and the label of their settings (see the module docstring)."""
NOT_SETTINGS = ("trial", "trials", "results_dir", "cache_dir", "n_jobs", "rerun_stale", "records", "seed")
"""Top-level config keys that are not settings: ipp.sweep.HASH_EXCLUDED (which trial, where, how to run it),
plus the seed, which with the trial index identifies a trial's random draws (trials of several seeds form one
sample; pairing matches on both)."""
RESTATED = ("options",)
"""Top-level config nodes whose recorded leaves restate settings of a group (ipp.sweep.OPTIONS: a trial records
``options.greedy_time`` only when its ``planner.greedy_time`` reads it, with the same value): left out of the pair
keys, where they would keep ipp (options.greedy_time) from pairing with coverage (options.viewpoints)."""
PAIR_DIMENSIONS = ("planner", "prior")
"""Paired comparisons vary one of these; column ``pair_<dimension>`` hashes a trial's settings without that
config group's keys, so two trials may pair only when it is equal (their settings differ only there)."""

STR_COLUMNS = ["experiment", "scene", "field", "prior", "planner", "config_hash", "code_version", "setting",
               *(f"pair_{d}" for d in PAIR_DIMENSIONS)]
INT_COLUMNS = ["trial", "seed", "n_seen", "replan"]
FLOAT_COLUMNS = ["t", "trace", "rmse", "nll", "x", "y", "z", "yaw", "observed_fraction", "path_length", "clearance",
                 "plan_s", "fallbacks"]
REQUIRED = [*CHOICES, "trial", "seed", "t", "trace", "rmse"]

META_KEY = b"ipp"
META_FIELDS = ["config_hash", "code_version", "git_sha", "status", "wall_s", "budget", "fallbacks",
               "prior_min_eigenvalue", "prior_correction"]
UNKNOWN_VERSION = "unknown"  # code_version of a trial recorded before the sweep wrote one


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


def settings(meta: dict) -> dict[str, str]:
    """A trial's settings: its recorded resolved ``config`` flattened to dotted keys → canonical JSON of the value,
    without :data:`NOT_SETTINGS`. A trial without a recorded config falls back to ``{"config_hash": ...}``."""
    config = meta.get("config")
    if not isinstance(config, dict):
        return {"config_hash": json.dumps(str(meta.get("config_hash", "")))}
    flat: dict[str, str] = {}

    def walk(node, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            flat[prefix[:-1]] = json.dumps(node, sort_keys=True, default=str)

    for key, value in config.items():
        if key not in NOT_SETTINGS:
            walk(value, f"{key}.")
    return flat


def _digest(flat: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:16]


def _without(flat: dict[str, str], *groups: str) -> dict[str, str]:
    return {k: v for k, v in flat.items() if not any(k == g or k.startswith(f"{g}.") for g in groups)}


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
    flat = settings(meta)
    budget, fallbacks = meta.get("budget"), meta.get("fallbacks")
    df["stem"] = path.stem
    df["budget"] = float(budget) if budget is not None else np.nan
    df["code_version"] = str(meta.get("code_version") or UNKNOWN_VERSION)
    df["fallbacks"] = float(fallbacks) if fallbacks is not None else np.nan
    df["setting"] = _digest(flat)
    for dimension in PAIR_DIMENSIONS:
        df[f"pair_{dimension}"] = _digest(_without(flat, dimension, *RESTATED))
    # A stable sort keeps the writer's order among equal times: "last record with t <= g" stays well defined.
    return plain_dtypes(df.sort_values("t", kind="stable").reset_index(drop=True)), flat


def read_trial(path: str | Path) -> pd.DataFrame:
    """One trial's records (R rows, one per image) sorted by t, with added per-trial columns from its metadata:
    `stem` (str), `budget` (float64 flight budget in s, NaN when absent), `code_version` (str, "unknown" when
    absent), `fallbacks` (float64 count of planner fallbacks, NaN when not recorded), `setting` (str, hash of
    :func:`settings`) and `pair_planner` / `pair_prior` (hash of the settings without that group)."""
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


def group_warnings(records: pd.DataFrame) -> list[str]:
    """One line per group (GROUP) whose trials come from several code versions, then one per group with a trial
    that fell back (planner fallbacks > 0)."""
    trials = records.drop_duplicates("stem")
    lines = []
    for key, group in trials.groupby(GROUP, sort=True):
        versions = group["code_version"].value_counts().sort_index()
        if len(versions) > 1:
            counts = ", ".join(f"{version[:12]}: {n}" for version, n in versions.items())
            lines.append(f"{_name(key)}: {len(group)} trials from {len(versions)} code versions ({counts}); "
                         "rerunning the sweep with rerun_stale=true brings them to the current one")
    for key, group in trials.groupby(GROUP, sort=True):
        fell = group[group["fallbacks"] > 0]
        if len(fell):
            lines.append(f"{_name(key)}: {int(fell['fallbacks'].sum())} planner fallbacks in {len(fell)} of "
                         f"{len(group)} trials (see planner_notes in their metadata)")
    return lines


def _warn(msg: str, kind: str = "note") -> None:
    print(f"{kind}: {msg}", file=sys.stderr)


def load_results(results_dir: str | Path) -> pd.DataFrame:
    """All trials' records as one table (sum of R over trials rows): the sweep's columns, the per-trial columns of
    :func:`read_trial` and `config`, the label of the trial's settings within its choices (:func:`label_configs`).

    Unreadable files are skipped with a note on stderr; :func:`group_warnings` go to stderr ("warning: ...").
    Raises NoResultsError when nothing is readable, MixingError when a group holds a trial twice.
    """
    frames, flats = [], {}
    for path in trial_files(results_dir):
        try:
            frame, flat = _read(path)
        except Exception as err:  # one bad file must not hide the others
            _warn(f"skipping {path.name}: {err}")
            continue
        if len(frame):
            frames.append(frame)
            flats[frame["setting"].iloc[0]] = flat
    if not frames:
        raise NoResultsError(f"no trial Parquet files with records in {results_dir}")
    df = pd.concat(frames, ignore_index=True)
    dupes = df.drop_duplicates("stem")["stem"].duplicated()
    if dupes.any():
        _warn("several trial files share a stem; aux lookup by stem is ambiguous")
    bare = [h for h, flat in flats.items() if list(flat) == ["config_hash"]]
    if bare:
        _warn(f"{df.loc[df['setting'].isin(bare), 'stem'].nunique()} trials record no config: grouped by their "
              "config_hash, never paired", "warning")
    df = label_configs(df, flats)
    for line in group_warnings(df):
        _warn(line, "warning")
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
