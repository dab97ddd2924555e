"""A results folder's files: which are trial files, their JSON metadata, and the aux files of one trial.

Layout (written by `python -m ipp.sweep`):

    RESULTS_DIR/<stem>.parquet             one row per camera image of one trial; schema metadata b"ipp" (JSON)
    RESULTS_DIR/_aux/<stem>.maps.parquet   per facet: truth, mean_/var_ start/middle/end; metadata times, scene_key
    RESULTS_DIR/_aux/<stem>.path.parquet   flown trajectory every 0.5 s: t, x, y, z, yaw, uav
    RESULTS_DIR/_aux/scene-<key>.parquet   mesh, one row per facet: corners x0..z2, mapped; metadata name
                                           (<key> may be a prefix of the maps' scene_key)
    RESULTS_DIR/_failed/<stem>.json        failed trials

Like pyarrow's dataset reader, files and folders whose names start with "_" or "." are not trial files. Everything
here is importable from :mod:`analysis.load` too.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

META_KEY = b"ipp"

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
