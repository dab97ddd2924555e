"""Content-hashed on-disk cache for scene precomputations (geodesics, priors, library visibility).

Every entry is one ``.npz`` file named by a SHA-256 of what it depends on. Writes go to a temporary file
in the same folder and are published with ``os.replace`` (atomic on POSIX), so a reader never sees half a
file. A per-entry ``flock`` makes concurrent processes compute an entry once: the first takes the lock and
computes, the others wait and then read. An entry that fails to load (truncated, corrupt, wrong keys) is
deleted and recomputed rather than trusted.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

CACHE_ENV = "IPP_CACHE_DIR"


def cache_dir(path: str | os.PathLike | None = None) -> Path:
    """The cache folder: ``path`` if given, else ``$IPP_CACHE_DIR``, else ``~/.cache/ipp``."""
    chosen = path or os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "ipp"
    return Path(chosen).expanduser()


def content_hash(*parts: object) -> str:
    """SHA-256 over arrays (dtype, shape and bytes) and the ``repr`` of anything else."""
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            array = np.ascontiguousarray(part)
            digest.update(f"{array.dtype.str}{array.shape}".encode())
            digest.update(array.tobytes())
        else:
            digest.update(repr(part).encode())
        digest.update(b"\x00")
    return digest.hexdigest()


def _load(path: Path, keys: tuple[str, ...] | None) -> dict[str, np.ndarray] | None:
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None
    if keys is not None and set(keys) - set(arrays):
        return None
    return arrays


def _save_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, **arrays)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def cached(
    kind: str,
    key: str,
    compute: Callable[[], dict[str, np.ndarray]],
    directory: str | os.PathLike | None = None,
    keys: tuple[str, ...] | None = None,
) -> dict[str, np.ndarray]:
    """Return the arrays stored under ``kind/key``, computing and storing them on a miss.

    ``keys`` lists the arrays a valid entry must hold; an entry lacking any is treated as corrupt.
    """
    folder = cache_dir(directory) / kind
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.npz"
    arrays = _load(path, keys) if path.exists() else None
    if arrays is not None:
        return arrays
    with open(folder / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also if this process dies
        arrays = _load(path, keys) if path.exists() else None  # another process may have finished it
        if arrays is None:
            arrays = {name: np.asarray(value) for name, value in compute().items()}
            _save_atomic(path, arrays)
    return arrays
