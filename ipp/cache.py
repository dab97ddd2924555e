"""Content-hashed on-disk cache for scene precomputations (geodesics, priors, library visibility).

Every entry is one ``.npz`` file named by a SHA-256 of what it depends on. Writes go to a temporary file
in the same folder and are published with ``os.replace`` (atomic on POSIX), so a reader never sees half a
file. A per-entry ``flock`` makes concurrent processes compute an entry once: the first takes the lock and
computes, the others wait and then read. An entry that fails to load (truncated, corrupt, wrong keys) is
recomputed rather than trusted: every array's zip CRC-32 is verified on load (``np.load`` alone checks it
only for members read to their end), and the rebuilt entry replaces the damaged one atomically.
Temporaries left by a writer that was killed are removed by the next writer of the same entry, under its
lock.
"""

from __future__ import annotations

import fcntl
import fnmatch
import glob
import hashlib
import logging
import os
import signal
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

CACHE_ENV = "IPP_CACHE_DIR"
KILL_ENV = "IPP_TEST_KILL"
"""Test hook, off unless set: ``IPP_TEST_KILL=<point>:<glob>`` SIGKILLs this process at the named point
(``cache`` or ``records``: a temporary file written and synced, not yet published; ``trial``: a mission
flown, nothing written yet) when the file or trial name matches the glob. Used by tests/test_reliability.py
to kill sweeps at exact points; costs one environment lookup per write."""

log = logging.getLogger(__name__)


def kill_point(point: str, name: str) -> None:
    """The :data:`KILL_ENV` test hook: SIGKILL this process here if the hook names ``point`` and ``name``."""
    spec = os.environ.get(KILL_ENV)
    if spec:
        where, _, pattern = spec.partition(":")
        if where == point and fnmatch.fnmatchcase(name, pattern or "*"):
            os.kill(os.getpid(), signal.SIGKILL)


def fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (POSIX: the directory entry is data of the folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some filesystems do not sync directories; the rename is still atomic
    finally:
        os.close(fd)


def available_cpus() -> int:
    """CPUs this process may run on: its affinity mask where the OS has one (a 1-CPU SLURM task or
    ``taskset`` sees 1, not the node's cores), else ``os.cpu_count()``. Sizes every process pool of the
    scene precomputations."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no sched_getaffinity (macOS, Windows)
        return os.cpu_count() or 1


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


def _load(path: Path, keys: tuple[str, ...] | None, quiet: bool = False) -> dict[str, np.ndarray] | None:
    """The entry's arrays, or None if it is missing, damaged or lacks one of ``keys`` (logged unless
    ``quiet``)."""
    if not path.exists():
        return None
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()  # CRC-32 of every member: catches flipped bytes anywhere
        if damaged is not None:
            raise zipfile.BadZipFile(f"bad CRC-32 in {damaged}")
        with np.load(path, allow_pickle=False) as data:
            arrays = {name: data[name] for name in data.files}
    except Exception as error:  # any failure to read back means: do not trust, rebuild
        if not quiet:
            log.warning("cache entry %s is damaged (%s: %s); rebuilding it", path, type(error).__name__, error)
        return None
    if keys is not None and set(keys) - set(arrays):
        if not quiet:
            log.warning("cache entry %s lacks %s; rebuilding it", path, sorted(set(keys) - set(arrays)))
        return None
    return arrays


def _temporaries(path: Path) -> list[Path]:
    """Temporaries of the entry at ``path`` (see :func:`_save_atomic`)."""
    return list(path.parent.glob(f"{glob.escape(path.name)}*.tmp"))


def _save_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            np.savez(handle, **arrays)
            handle.flush()
            os.fsync(handle.fileno())
        kill_point("cache", f"{path.parent.name}/{path.name}")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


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
    arrays = _load(path, keys)
    if arrays is not None:
        return arrays
    with open(folder / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also if this process dies
        arrays = _load(path, keys, quiet=True)  # another process may have finished it
        if arrays is None:
            for stale in _temporaries(path):  # only the lock holder writes this entry: these are orphans
                stale.unlink(missing_ok=True)
            arrays = {name: np.asarray(value) for name, value in compute().items()}
            _save_atomic(path, arrays)
    return arrays
