"""Read a sweep's RESULTS_DIR: trial records, per-trial metadata and the aux files of a trial.

Layout (written by `python -m ipp.sweep`):

    RESULTS_DIR/<stem>.parquet             one row per camera image of one trial; schema metadata b"ipp" (JSON)
    RESULTS_DIR/_aux/<stem>.maps.parquet   per facet: truth, mean_/var_ start/middle/end; metadata times, scene_key
    RESULTS_DIR/_aux/<stem>.path.parquet   flown trajectory every 0.5 s: t, x, y, z, yaw
    RESULTS_DIR/_aux/scene-<key>.parquet   mesh, one row per facet: corners x0..z2, mapped; metadata name
                                           (<key> may be a prefix of the maps' scene_key)
    RESULTS_DIR/_failed/<stem>.json        failed trials

Like pyarrow's dataset reader, files and folders whose names start with "_" or "." are not trial files.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

GROUP = ["experiment", "scene", "field", "prior", "planner"]
"""Columns that identify a group of trials that differ only by seed/trial (one curve in a figure)."""

STR_COLUMNS = ["experiment", "scene", "field", "prior", "planner", "config_hash"]
INT_COLUMNS = ["trial", "seed", "n_seen", "replan"]
FLOAT_COLUMNS = ["t", "trace", "rmse", "nll", "x", "y", "z", "yaw", "path_length", "clearance", "plan_s"]
REQUIRED = [*GROUP, "trial", "seed", "t", "trace", "rmse"]

META_KEY = b"ipp"
META_FIELDS = ["config_hash", "git_sha", "status", "wall_s", "budget", "prior_min_eigenvalue", "prior_correction"]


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


def read_trial(path: str | Path) -> pd.DataFrame:
    """One trial's records (R rows, one per image) sorted by t, with added columns `stem` (str) and
    `budget` (float64, the metadata's flight budget in s, NaN when absent)."""
    path = Path(path)
    df = plain_dtypes(pq.read_table(path).to_pandas())
    missing = [c for c in REQUIRED if c not in df]
    if missing:
        raise ValueError(f"{path.name}: missing columns {missing}")
    budget = read_metadata(path).get("budget")
    df["stem"] = path.stem
    df["budget"] = float(budget) if budget is not None else np.nan
    # A stable sort keeps the writer's order among equal times: "last record with t <= g" stays well defined.
    return df.sort_values("t", kind="stable").reset_index(drop=True)


def _warn(msg: str) -> None:
    print(f"note: {msg}", file=sys.stderr)


def load_results(results_dir: str | Path) -> pd.DataFrame:
    """All trials' records as one table (sum of R over trials rows): the sweep's columns plus `stem`, `budget`.

    Unreadable files are skipped with a note on stderr. Raises NoResultsError when nothing is readable.
    """
    frames = []
    for path in trial_files(results_dir):
        try:
            frames.append(read_trial(path))
        except Exception as err:  # one bad file must not hide the others
            _warn(f"skipping {path.name}: {err}")
    frames = [f for f in frames if len(f)]
    if not frames:
        raise NoResultsError(f"no trial Parquet files with records in {results_dir}")
    df = pd.concat(frames, ignore_index=True)
    dupes = df.drop_duplicates("stem")["stem"].duplicated()
    if dupes.any():
        _warn("several trial files share a stem; aux lookup by stem is ambiguous")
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
    """The flown trajectory (P rows: t, x, y, z, yaw) sorted by t."""
    df = pq.read_table(path).to_pandas().astype("float64")
    return df.sort_values("t").reset_index(drop=True)


def read_scene(path: str | Path) -> Mesh:
    """The mesh of `_aux/scene-<key>.parquet` as a Mesh (triangles (F, 3, 3), facets sorted by id)."""
    df = pq.read_table(path).to_pandas().sort_values("facet")
    cols = [f"{a}{i}" for i in range(3) for a in "xyz"]
    tri = df[cols].to_numpy(dtype="float64").reshape(-1, 3, 3)
    mapped = df["mapped"].to_numpy(dtype=bool) if "mapped" in df else np.ones(len(df), dtype=bool)
    name = read_metadata(path).get("name", Path(path).stem)
    return Mesh(facet=df["facet"].to_numpy(dtype="int64"), triangles=tri, mapped=mapped, name=str(name))
