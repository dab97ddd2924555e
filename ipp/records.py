"""Trial records: one Parquet file per trial, written atomically, so that sweeps resume and never duplicate.

Layout of a results folder (``pandas.read_parquet(results_dir)`` loads every trial as one table: pyarrow
skips the ``_``-prefixed folders and the ``.``-prefixed temporary files)::

    <stem>.parquet                    one row per image; run metadata in the schema metadata key b"ipp"
    _aux/<stem>.maps.parquet          per facet: truth and map mean / variance at start, middle, end
    _aux/<stem>.path.parquet          the flown path every 0.5 s
    _aux/scene-<key>.parquet          the mesh (triangle corners, mapped flag), once per scene
    _failed/<stem>.json               a trial that raised: its traceback (retried on the next run)
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

META_KEY = b"ipp"
COLUMNS = ("experiment", "scene", "field", "prior", "planner", "trial", "seed", "config_hash", "t", "trace",
           "rmse", "nll", "x", "y", "z", "yaw", "n_seen", "path_length", "clearance", "plan_s", "replan")


def _atomic(path: Path, write) -> None:
    """Call ``write(temporary_path)`` then publish it at ``path`` with one ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(temporary)
        with open(temporary, "rb") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_table(path: Path, table: pd.DataFrame, metadata: dict) -> None:
    """Write ``table`` as Parquet with ``metadata`` (JSON) under the schema key b"ipp", atomically."""
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    arrow = arrow.replace_schema_metadata({**(arrow.schema.metadata or {}),
                                           META_KEY: json.dumps(metadata, default=_plain).encode()})
    _atomic(Path(path), lambda temporary: pq.write_table(arrow, temporary))


def read_metadata(path: Path) -> dict:
    """The b"ipp" metadata of a Parquet file written by :func:`write_table`."""
    return json.loads(pq.read_schema(path).metadata[META_KEY])


def _plain(value):
    """JSON fallback for numpy scalars and arrays."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def trial_table(records: list[dict], labels: dict) -> pd.DataFrame:
    """The tidy table of one trial: ``labels`` (experiment, scene, ..., config_hash) repeated on every row."""
    table = pd.DataFrame.from_records(records)
    for name, value in labels.items():
        table[name] = value
    table = table[list(COLUMNS)]
    integers = ["trial", "seed", "n_seen", "replan"]
    return table.astype({name: "int64" for name in integers})


def is_complete(path: Path) -> bool:
    """A trial file that exists and reads back with status ``ok`` (a damaged file is not complete)."""
    try:
        return read_metadata(path).get("status") == "ok"
    except (OSError, KeyError, ValueError, pa.ArrowException):
        return False


def write_failure(path: Path, metadata: dict) -> None:
    """Record a failed trial (status, traceback, config) as JSON, atomically."""
    text = json.dumps(metadata, indent=2, default=_plain)
    _atomic(Path(path), lambda temporary: Path(temporary).write_text(text))


def scene_table(vertices: np.ndarray, faces: np.ndarray, mapped: np.ndarray) -> pd.DataFrame:
    """One row per facet: its corners ``x0 … z2`` (m) and whether it is mapped (for the 3D figures)."""
    corners = vertices[faces].reshape(len(faces), 9)
    names = [f"{axis}{corner}" for corner in range(3) for axis in "xyz"]
    table = pd.DataFrame(corners, columns=names)
    table.insert(0, "facet", np.arange(len(faces), dtype=np.int64))
    table["mapped"] = np.asarray(mapped, dtype=bool)
    return table
