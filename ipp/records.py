"""Trial records: one Parquet file per trial, written atomically, so that sweeps resume and never duplicate.

Layout of a results folder (``pandas.read_parquet(results_dir)`` loads every trial as one table: pyarrow
skips the ``_``-prefixed folders and the ``.``-prefixed temporary files)::

    <stem>.parquet                    one row per image; run metadata in the schema metadata key b"ipp"
    _aux/<stem>.maps.parquet          per facet: truth and map mean / variance at start, middle, end
    _aux/<stem>.path.parquet          the flown path every 0.5 s, per UAV (``uav`` column)
    _aux/scene-<key>.parquet          the mesh (triangle corners, mapped flag), once per scene
    _failed/<stem>.json               a trial that raised: its traceback (retried on the next run)

Every file is written to a ``.``-prefixed temporary in the same folder (named after the target, the host
and the writer's process id), synced, and published with one ``os.replace``: a killed writer leaves at most
a temporary, which no reader picks up and :func:`remove_stale_temporaries` deletes on the next run. Files
carry Parquet page checksums over the data and a digest (:data:`DIGEST_KEY`) over the rest (column names
and types, row count, metadata); :func:`is_complete` checks both and reads the whole file back, so a
damaged trial file counts as missing and its trial is rerun.

The metadata records the configuration (``config``, ``config_hash``) and the code that ran it
(``code_version``, a hash of the ``ipp`` package's source, and ``git_sha``); a resumed sweep keeps complete
trials of another code version unless ``rerun_stale=true`` (see :mod:`ipp.sweep`), and the numeric environment
that computed it (``numeric_env``, ``numeric_env_id``: :func:`numeric_env`), since the last bits of a result depend
on numpy's SIMD dispatch and the BLAS kernel.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ipp.cache import fsync_folder, kill_point
from ipp.provenance import numeric_env, numeric_env_id, numeric_provenance  # noqa: F401 (their old home)

META_KEY = b"ipp"
DIGEST_KEY = b"ipp_sha256"
"""SHA-256 of what Parquet's page checksums do not cover: column names and types, row count and the other
schema metadata (ours and pandas')."""
COLUMNS = ("experiment", "scene", "field", "prior", "map", "planner", "trial", "seed", "config_hash", "t", "trace",
           "rmse", "nll", "x", "y", "z", "yaw", "n_seen", "observed_fraction", "path_length", "clearance", "plan_s",
           "replan", "uav", "variance_hat", "lengthscale_hat", "learn_s")
"""Columns of a trial's records, one row per image (see :func:`ipp.mission.run_mission` for their meaning, and
:mod:`ipp.fleet` for ``uav``, ``variance_hat``, ``lengthscale_hat``, ``learn_s``)."""
FLEET_DEFAULTS = {"uav": 0, "variance_hat": float("nan"), "lengthscale_hat": float("nan"), "learn_s": float("nan")}
"""The fleet and learning columns of a mission flown by :func:`ipp.mission.run_mission` (one UAV, nothing learned)."""


def _host() -> str:
    return socket.gethostname().replace(".", "_").replace("-", "_") or "host"


def _atomic(path: Path, write) -> None:
    """Call ``write(temporary_path)`` then publish it at ``path`` with one ``os.replace``.

    The temporary is ``.<name>.<host>-<pid>.<random>.tmp`` beside ``path``: hidden from dataset readers, and
    attributable to its writer so that a later run can delete it once that process is gone.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{_host()}-{os.getpid()}.",
                                     suffix=".tmp")
    os.close(fd)
    try:
        write(temporary)
        with open(temporary, "rb") as handle:
            os.fsync(handle.fileno())
        kill_point("records", path.name)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_temporaries(folder: Path) -> int:
    """Delete the temporaries in ``folder`` (not recursive) whose writer, a process on this host, is gone
    (killed mid-write); returns how many. Temporaries of live processes and of other hosts are kept."""
    removed = 0
    for temporary in Path(folder).glob(".*.tmp"):
        try:
            _, writer, _ = temporary.name[:-len(".tmp")].rsplit(".", 2)
            host, pid = writer.rsplit("-", 1)
            pid = int(pid)
        except ValueError:
            continue  # not one of ours
        if host == _host() and not _alive(pid):
            temporary.unlink(missing_ok=True)
            removed += 1
    return removed


def _digest(schema: pa.Schema, rows: int) -> bytes:
    digest = hashlib.sha256(f"{schema.remove_metadata().to_string()}\x00{rows}\x00".encode())
    metadata = schema.metadata or {}
    for key in sorted(k for k in metadata if k != DIGEST_KEY):
        digest.update(key + b"\x00" + metadata[key] + b"\x00")
    return digest.hexdigest().encode()


def write_table(path: Path, table: pd.DataFrame, metadata: dict) -> None:
    """Write ``table`` as Parquet with ``metadata`` (JSON) under the schema key b"ipp", atomically, with
    page checksums over the data and a digest over the schema metadata (see :func:`is_complete`)."""
    arrow = pa.Table.from_pandas(table, preserve_index=False)
    arrow = arrow.replace_schema_metadata({**(arrow.schema.metadata or {}),
                                           META_KEY: json.dumps(metadata, default=_plain).encode()})
    arrow = arrow.replace_schema_metadata({**arrow.schema.metadata, DIGEST_KEY: _digest(arrow.schema, len(arrow))})
    _atomic(Path(path), lambda temporary: pq.write_table(arrow, temporary, write_page_checksum=True))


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
    for name, value in FLEET_DEFAULTS.items():
        if name not in table:
            table[name] = value
    table = table[list(COLUMNS)]
    integers = ["trial", "seed", "n_seen", "replan", "uav"]
    return table.astype({name: "int64" for name in integers})


def complete_metadata(path: Path) -> dict | None:
    """The b"ipp" metadata of a complete trial file, else None. Complete: the file exists, has status ``ok``,
    its metadata matches its digest and its data reads back whole with valid page checksums. A damaged file
    is not complete: the trial runs again and replaces it."""
    try:
        parquet = pq.ParquetFile(path, page_checksum_verification=True)
        schema = parquet.schema_arrow
        digest = (schema.metadata or {}).get(DIGEST_KEY)
        if digest is not None and digest != _digest(schema, parquet.metadata.num_rows):
            return None  # (files from before digests were written have none: they count if they read back)
        meta = json.loads(schema.metadata[META_KEY])
        if meta.get("status") != "ok":
            return None
        return meta if parquet.read().num_rows == parquet.metadata.num_rows > 0 else None
    except Exception:  # unreadable in any way: not complete
        return None


def is_complete(path: Path) -> bool:
    """Whether ``path`` is a complete trial file (see :func:`complete_metadata`)."""
    return complete_metadata(path) is not None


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
