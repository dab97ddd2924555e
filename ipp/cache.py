"""Content-hashed on-disk cache for scene precomputations (geodesics, priors, library visibility).

Every entry is one ``.npz`` file named by a SHA-256 of what it depends on. Writes go to a temporary file
in the same folder and are published with ``os.replace`` (atomic on POSIX), so a reader never sees half a
file. A per-entry ``flock`` makes concurrent processes compute an entry once: the first takes the lock and
computes, the others wait and then read. An entry that fails to load (truncated, corrupt, wrong keys) is
recomputed rather than trusted: every array's zip CRC-32 is verified on load (``np.load`` alone checks it
only for members read to their end), and the rebuilt entry replaces the damaged one atomically.
Temporaries left by a writer that was killed are removed by the next writer of the same entry, under its
lock.

One-off precomputations are announced: on a miss of a kind listed in :data:`ONE_OFFS` (geodesics, the mGP prior
and its PSD repair, the ESDF, the viewpoint library, the best-yaw table, ...) a line on stderr says what is
computed and roughly how long it takes (a measured rate × the size the caller passes), and another one how long
it took. The time a process spends in them (or waiting for another process computing one) adds up in
:func:`one_off_seconds`, which the sweep's ETA leaves out.

Entries are keyed on the code that computes them: a producing module puts :func:`code_key` of itself into its
keys (a hash of its source and of every ``ipp`` module it imports, transitively), so editing the ESDF or the
library construction misses the cache with no constant to bump.
"""

from __future__ import annotations

import ast
import fcntl
import fnmatch
import functools
import glob
import hashlib
import logging
import os
import signal
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CACHE_ENV = "IPP_CACHE_DIR"
KILL_ENV = "IPP_TEST_KILL"
"""Test hook, off unless set: ``IPP_TEST_KILL=<point>:<glob>`` SIGKILLs this process at the named point
(``cache`` or ``records``: a temporary file written and synced, not yet published; ``trial``: a mission
flown, nothing written yet) when the file or trial name matches the glob. Used by tests/test_reliability.py
to kill sweeps at exact points; costs one environment lookup per write."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OneOff:
    """A kind of one-off precomputation: ``what`` it is (``{size}`` and ``{rank}`` are filled in), an estimate
    ``seconds(size, workers, rank)`` and the measurement the estimate rests on (``basis``). ``rank`` is the
    entry's K (eigenpairs, landmarks) where its cost depends on one, else 0."""

    what: str
    seconds: Callable[[int, int, int], float]
    basis: str


ONE_OFFS = {
    "geodesic:exact": OneOff("exact geodesic distances between {size} facet centres (Eq. 1, MMP)",
                             lambda n, w, k: 0.065 * n * (n / 2224) ** 1.6 / w,
                             "65 ms per facet at 2224 facets, growing as F^2.6 (tank: 69 s measured on 2 cores)"),
    "geodesic:heat": OneOff("heat-method geodesic distances between {size} facet centres (Eq. 1)",
                            lambda n, w, k: 0.003 * n * (n / 2000) ** 1.06 / w,
                            "3 ms per facet at 2k facets, growing as F^1.06 (the scale curve's heat/src)"),
    "prior": OneOff("prior covariance of {size} facets with its PSD repair (one F×F eigendecomposition)",
                    lambda n, w, k: 6.0 * (n / 2224) ** 3, "6 s CPU at 2224 facets on one thread, F^3"),
    "prior-min-eig": OneOff("smallest eigenvalue of the {size}-facet Euclidean Matérn prior",
                            lambda n, w, k: 3.0 * (n / 2224) ** 3, "assumed half the repair's eigendecomposition, F^3"),
    "prior-basis:laplace_beltrami": OneOff(
        "low-rank prior basis: {rank} Laplace–Beltrami eigenpairs of {size} facets",
        lambda n, w, k: 1.35e-7 * n * k**1.5,
        "1.35e-7 s · F · K^1.5, fitted to the scale curve: tank K = 260 and airliner K = 704 at 2k–100k facets, "
        "within 15 % (airliner 100k: 252 s)"),
    "prior-basis:nystrom": OneOff(
        "low-rank prior basis: geodesics from {rank} landmarks over {size} facets",
        lambda n, w, k: 0.003 * k * (n / 2000) ** 1.06,
        "not measured: the heat method's all-pairs rate per source, 3 ms at 2k facets growing as F^1.06 (the "
        "auto method above 4000 facets; exact MMP sources below cost ≈ 20× more)"),
    "esdf": OneOff("collision distance field (ESDF) on {size} grid nodes",
                   lambda n, w, k: 5e-6 * n, "1 s CPU for the tank box's 219k nodes at 0.5 m"),
    "library": OneOff("viewpoint library and its visibility over {size} facets",
                      lambda n, w, k: 1e-4 * n, "0.2 s CPU for the 2224-facet tank"),
    "yaw-table": OneOff("best-yaw table on {size} grid nodes", lambda n, w, k: 1.2e-3 * n,
                        "8 s CPU for the tank box's 6859 nodes"),
}
"""The announced kinds of :func:`cached` (``kind`` or ``kind:variant``), with estimates from rates measured on this
project's 2-core machine (CPU seconds of one process; a machine shared with other jobs takes longer in wall time:
the done line gives both)."""

_one_off = {"seconds": 0.0, "depth": 0}  # this process's time in one-off precomputations (or waiting for another's);
# depth: one-offs in progress (the mGP prior computes the geodesics inside its own miss: counted once)


_lookups: dict[str, dict[str, int]] = {}  # this process's look-ups of cached(), per kind (see cache_lookups)
LOOKUPS = ("hit", "computed", "waited")


def cache_lookups() -> dict[str, dict[str, int]]:
    """This process's look-ups of :func:`cached` so far, ``{kind: {"hit": n, "computed": n, "waited": n}}``: read
    from disk, a miss computed here, a miss that another process computed while this one waited for it. A copy:
    the difference of two is what happened in between (a trial's cache state, :func:`ipp.provenance.cache_use`)."""
    return {kind: dict(counts) for kind, counts in _lookups.items()}


def _count(kind: str, outcome: str) -> None:
    _lookups.setdefault(kind, dict.fromkeys(LOOKUPS, 0))[outcome] += 1


def one_off_seconds() -> float:
    """Seconds this process has spent in one-off precomputations so far (cache misses of :data:`ONE_OFFS`
    kinds, including waits for another process computing the same entry)."""
    return _one_off["seconds"]


def _say(text: str) -> None:
    """A line on stderr; on a terminal it first clears the line (the sweep's live progress line may be there)."""
    prefix = "\r\033[K" if sys.stderr.isatty() else ""
    print(f"{prefix}[ipp] {text}", file=sys.stderr, flush=True)


def format_seconds(seconds: float) -> str:
    """``42 s``, ``3m05s``, ``2h10m``."""
    seconds = max(0.0, float(seconds))
    if seconds < 60:
        return f"{seconds:.0f} s" if seconds >= 1 else f"{seconds:.1f} s"
    minutes, rest = divmod(int(round(seconds)), 60)
    return f"{minutes}m{rest:02d}s" if minutes < 60 else f"{minutes // 60}h{minutes % 60:02d}m"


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


_PACKAGE = Path(__file__).resolve().parent  # the ipp package (this module's folder): the code that keys entries


def _module_file(name: str) -> Path | None:
    """The source file of ``ipp`` module ``name`` (``ipp.map.dense`` -> ``ipp/map/dense.py``, a package ->
    its ``__init__.py``), found by path alone (no import: a module calls :func:`code_key` while it imports), or
    None when ``name`` is not an ``ipp`` module."""
    head, *rest = name.split(".")
    if head != _PACKAGE.name:
        return None
    base = _PACKAGE.joinpath(*rest)
    for candidate in ((base.parent / f"{base.name}.py") if rest else None, base / "__init__.py"):
        if candidate is not None and candidate.is_file():
            return candidate
    return None


@functools.cache
def _imported(name: str) -> frozenset[str]:
    """The ``ipp`` modules module ``name`` imports anywhere (function-level imports too): ``from ipp import
    checks`` names ``ipp.checks``, ``from ipp.cache import cached`` names ``ipp.cache``. Parsed once per process."""
    path = _module_file(name)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_bytes())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, one level up per extra dot
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            submodules = {f"{base}.{alias.name}" for alias in node.names if _module_file(f"{base}.{alias.name}")}
            found.update(submodules)
            if len(submodules) < len(node.names):  # some names are attributes of base itself
                found.add(base)
    return frozenset(module for module in found if _module_file(module) is not None)


def code_modules(name: str) -> list[str]:
    """``name`` and the ``ipp`` modules it imports, transitively, sorted: what :func:`code_key` covers."""
    if _module_file(name) is None:
        raise ValueError(f"code_key: name={name!r}, expected an ipp module (e.g. 'ipp.geometry')")
    seen, todo = set(), [name]
    while todo:
        module = todo.pop()
        if module not in seen:
            seen.add(module)
            todo.extend(_imported(module) - seen)
    return sorted(seen)


@functools.cache
def code_key(name: str) -> str:
    """SHA-256 of the source of ``ipp`` module ``name`` and of every ``ipp`` module it imports, transitively
    (:func:`code_modules`; function-level imports too: a missed dependency would serve stale entries), each as
    its path and bytes: the part of a cache key that names the code computing the entry, in place of hand-bumped
    ``*_VERSION`` constants. Memoised per process: the key of the code this process imported (about 0.1 s once).
    Packages outside ``ipp`` (numpy, scipy) are not part of it: the records' ``versions`` and ``numeric_env``
    name them.
    """
    digest = hashlib.sha256()
    for module in code_modules(name):
        digest.update(f"{module}\x00".encode() + _module_file(module).read_bytes() + b"\x00")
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
    size: int | None = None,
    variant: str = "",
    workers: int = 1,
    rank: int = 0,
) -> dict[str, np.ndarray]:
    """Return the arrays stored under ``kind/key``, computing and storing them on a miss.

    ``keys`` lists the arrays a valid entry must hold; an entry lacking any is treated as corrupt. A miss of a
    :data:`ONE_OFFS` kind (``kind:variant`` first, then ``kind``) is announced on stderr with what it is and an
    estimate from ``size`` (facets or grid nodes, as the entry says), ``workers`` (processes computing it) and
    ``rank`` (the entry's K, for the kinds whose cost depends on one).
    """
    folder = cache_dir(directory) / kind
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{key}.npz"
    arrays = _load(path, keys)
    if arrays is not None:
        _count(kind, "hit")
        return arrays
    one_off = ONE_OFFS.get(f"{kind}:{variant}") or ONE_OFFS.get(kind)
    started, cpu = time.perf_counter(), time.process_time()
    what = one_off.what.format(size=size if size is not None else "?", rank=rank) if one_off else kind
    _one_off["depth"] += bool(one_off)
    try:
        arrays, outcome = _compute_locked(folder, path, key, keys, compute, one_off, what, size, workers, rank,
                                          started, cpu)
        _count(kind, outcome)
    finally:
        _one_off["depth"] -= bool(one_off)
    if one_off and _one_off["depth"] == 0:
        _one_off["seconds"] += time.perf_counter() - started
    return arrays


def _compute_locked(folder: Path, path: Path, key: str, keys, compute, one_off: OneOff | None, what: str,
                    size: int | None, workers: int, rank: int, started: float,
                    cpu: float) -> tuple[dict[str, np.ndarray], str]:
    """:func:`cached`'s miss: under the entry's lock, read what another process wrote (``"waited"``) or compute
    and store it (``"computed"``), announcing a one-off; returns the arrays and which of the two it was."""
    with open(folder / f"{key}.lock", "w") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # another process computes it: say so, then wait for it
            if one_off:
                _say(f"waiting for another process computing the {what}")
            fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also if this process dies
        arrays = _load(path, keys, quiet=True)  # another process may have finished it
        outcome = "waited" if arrays is not None else "computed"
        if arrays is None:
            for stale in _temporaries(path):  # only the lock holder writes this entry: these are orphans
                stale.unlink(missing_ok=True)
            if one_off:
                estimate = (f"~{format_seconds(one_off.seconds(size, max(1, workers), rank))}"
                            f"{f' on {workers} processes' if workers > 1 else ''} (estimate: {one_off.basis})"
                            if size is not None else "time unknown")
                _say(f"one-off, cached for later runs: {what}, {estimate}")
            arrays = {name: np.asarray(value) for name, value in compute().items()}
            _save_atomic(path, arrays)
            if one_off:
                _say(f"one-off done: {what} in {format_seconds(time.perf_counter() - started)} "
                     f"({format_seconds(time.process_time() - cpu)} CPU in this process)")
    return arrays, outcome
