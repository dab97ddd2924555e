"""Provenance of a trial: the code that ran it, the packages and the numeric environment that computed it.

Each trial records (:func:`provenance`) its code version (:func:`code_version`, a hash of the ``ipp`` package's
``.py`` files, and ``git_sha``, the commit when there is one), the code version of every plug-in folder
(``plugin_versions``: :func:`ipp.plugins.code_versions`), the package versions (:data:`PACKAGES`) and the
numeric environment (``numeric_env``, ``numeric_env_id``: :func:`numeric_env`), since the last bits of a
result depend on numpy's SIMD dispatch and the BLAS kernel; the ``machine``; the sweep's ``command`` line as typed
(:data:`COMMAND_ENV`) and the trial's cache state (``cache``: :func:`cache_use`). None of this is part of the
configuration hash (an edit that changes no result must not rerun a sweep): a resumed sweep compares the code
version itself.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from importlib import metadata
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info

PACKAGES = ("ipp", "numpy", "scipy", "threadpoolctl", "trimesh", "embreex", "rtree", "networkx", "manifold3d",
            "pygeodesic", "potpourri3d", "robust-laplacian", "cma", "hydra-core", "omegaconf", "pandas", "pyarrow",
            "joblib")
"""Every package whose version can change a result (the imports of ipp/: numerics, meshes and their ray casting,
proximity, normals repair and booleans, geodesics, the Laplacian, CMA-ES, config composition, records), recorded per
trial as ``versions``."""


COMMAND_ENV = "IPP_SWEEP_COMMAND"
"""The sweep's command line as typed (``ipp sweep experiment=planners results_dir=R``), set by :func:`ipp.sweep.main`
and inherited by the launcher's worker processes (joblib's, submitit's; the Dask launcher forwards it); a trial
records it as ``command`` (None when no sweep set it: a trial run by hand)."""


def git_sha() -> str:
    """The commit of the code that runs, or "unknown": the repository holding the package (an editable
    install), else the checkout in the working folder if it holds that very code (``pip install .`` copies the
    package out of its clone, and the recipes run from the clone): its ``ipp/`` sources hash to
    :func:`code_version` and git sees no edit of ``ipp/`` since HEAD."""
    package = Path(__file__).resolve().parent
    sha = _git(package, "rev-parse", "HEAD")
    if sha is not None:
        return sha
    checkout = _git(Path.cwd(), "rev-parse", "--show-toplevel")
    if checkout is None or not (Path(checkout) / "ipp").is_dir():
        return "unknown"
    same = source_hash(Path(checkout) / "ipp") == source_hash(package)
    clean = _git(Path(checkout), "status", "--porcelain", "--", "ipp") == ""
    return (_git(Path(checkout), "rev-parse", "HEAD") or "unknown") if same and clean else "unknown"


def _git(folder: Path, *args: str) -> str | None:
    """``git -C folder ARGS``'s output, stripped, or None when git fails (no repository, no git)."""
    try:
        return subprocess.run(["git", *args], cwd=folder, capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None


def source_hash(root: Path) -> str:
    """SHA-256 over the ``.py`` files under ``root`` (relative path and bytes of each, sorted by path)."""
    digest = hashlib.sha256()
    for path in sorted(Path(root).rglob("*.py"), key=lambda p: p.relative_to(root).as_posix()):
        digest.update(path.relative_to(root).as_posix().encode() + b"\x00" + path.read_bytes() + b"\x00")
    return digest.hexdigest()


def code_version() -> str:
    """The code that runs trials: :func:`source_hash` of the installed ``ipp`` package (about 1 ms; not
    cached, because a module-level cache would not pickle into joblib's workers when this runs as __main__).

    Unlike ``git rev-parse`` it works for a non-editable install (CI installs from a clean clone into
    site-packages, where there is no repository: ``git_sha`` is "unknown" there) and ignores edits outside the
    package's code (README, tests, the configs, which the config hash covers).
    """
    return source_hash(Path(__file__).resolve().parent)


def versions() -> dict[str, str]:
    """``{package: version}`` of :data:`PACKAGES` ("missing" for one not installed)."""
    found = {}
    for package in PACKAGES:
        try:
            found[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            found[package] = "missing"
    return found


def numeric_env() -> dict:
    """What decides the last bits of this process's arithmetic, JSON-able: numpy's SIMD dispatch (``numpy_simd``:
    the build's ``baseline`` and the dispatch targets ``found`` on this CPU at run time, after
    ``NPY_DISABLE_CPU_FEATURES``, from the public ``numpy.show_config(mode="dicts")``), that variable and
    ``OPENBLAS_CORETYPE`` as set (or ""), and every BLAS library loaded (``threadpoolctl.threadpool_info()``:
    implementation, version, kernel architecture, threads, file name), sorted by file name."""
    import scipy.linalg  # noqa: F401 (loads scipy's BLAS too: the list is the same whatever the caller imported)

    simd = np.show_config(mode="dicts")["SIMD Extensions"]
    blas = [{"internal_api": info.get("internal_api"), "version": info.get("version"),
             "architecture": info.get("architecture"), "num_threads": info.get("num_threads"),
             "filepath": os.path.basename(info.get("filepath") or "")}
            for info in threadpool_info() if info.get("user_api") == "blas"]
    return {"numpy_simd": {"baseline": list(simd["baseline"]), "found": list(simd.get("found", []))},
            "npy_disable_cpu_features": os.environ.get("NPY_DISABLE_CPU_FEATURES", ""),
            "blas": sorted(blas, key=lambda library: library["filepath"]),
            "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE", "")}


def numeric_env_id(env: dict) -> str:
    """A short stable name of a :func:`numeric_env`: equal names, same numeric environment. The SIMD targets
    (baseline and found, ``+``-joined), each BLAS (implementation, version, kernel) and the thread counts:
    ``X86_V2+X86_V3+X86_V4+AVX512_ICL|openblas 0.3.30 SkylakeX, openblas 0.3.31.188.0 SkylakeX|1 thread``."""
    simd = "+".join([*env["numpy_simd"]["baseline"], *env["numpy_simd"]["found"]])
    blas = ", ".join(f"{b['internal_api']} {b['version']} {b['architecture']}" for b in env["blas"]) or "no BLAS"
    threads = sorted({b["num_threads"] for b in env["blas"]}, key=str)
    return f"{simd}|{blas}|{'/'.join(map(str, threads)) or '?'} thread{'s' if threads != [1] else ''}"


def numeric_provenance() -> dict:
    """The metadata keys ``numeric_env`` and ``numeric_env_id`` of this process, as it is now (call it where the
    trial computed: the thread count is the one in force)."""
    env = numeric_env()
    return {"numeric_env": env, "numeric_env_id": numeric_env_id(env)}


def machine() -> dict:
    """The machine that ran a trial, JSON-able: ``cpu`` (the processor's model name: Linux's /proc/cpuinfo, else
    ``platform.processor()``), ``cpus`` (logical CPUs this process may use), ``memory_gb`` (physical memory, or
    None where the OS does not say), ``system`` (``platform.platform()``) and ``python`` (its version)."""
    import platform

    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        models = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text(errors="replace").splitlines()
                  if line.startswith("model name")]
        cpu = models[0] if models else cpu
    try:
        memory = round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1e9, 1)
    except (ValueError, OSError, AttributeError):  # no such sysconf name on this OS
        memory = None
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cpus": cpus, "memory_gb": memory, "system": platform.platform(),
            "python": platform.python_version()}


def cache_use(lookups_before: dict[str, dict[str, int]], one_off_before: float) -> dict:
    """The cache state of a trial: what this process's cache look-ups (:func:`ipp.cache.cache_lookups`) and one-off
    seconds (:func:`ipp.cache.one_off_seconds`) added since ``lookups_before`` and ``one_off_before`` (taken as
    the trial started). ``state``: ``"warm"`` every look-up read an entry from disk, ``"cold"`` some entry was
    missing (computed here, or by another process while this one waited), ``"none"`` no look-up;
    ``lookups``: ``{kind: {"hit": n, "computed": n, "waited": n}}`` of the kinds looked up; ``one_off_s``: the
    seconds spent in one-off precomputations (or waiting for them)."""
    from ipp.cache import LOOKUPS, cache_lookups, one_off_seconds

    now, used = cache_lookups(), {}
    for kind, counts in now.items():
        before = lookups_before.get(kind, {})
        delta = {outcome: counts[outcome] - before.get(outcome, 0) for outcome in LOOKUPS}
        if any(delta.values()):
            used[kind] = delta
    missed = any(counts["computed"] or counts["waited"] for counts in used.values())
    return {"state": "cold" if missed else "warm" if used else "none", "lookups": dict(sorted(used.items())),
            "one_off_s": one_off_seconds() - one_off_before}


def machine_load() -> list[float] | None:
    """The machine's 1-, 5- and 15-minute load averages (``os.getloadavg``, to 0.01), or None where the OS keeps
    none: a trial records them at its start and end, so a page can say its wall times were shared."""
    if not hasattr(os, "getloadavg"):  # Windows
        return None
    try:
        return [round(value, 2) for value in os.getloadavg()]
    except OSError:  # "load average unobtainable"
        return None


def provenance(version: str) -> dict:
    """A trial's provenance metadata: ``code_version`` (``version``, :func:`code_version` as the trial read it
    before running), ``git_sha``, ``plugin_versions``, ``versions``, the numeric environment now, the
    :func:`machine` and the sweep's ``command`` (:data:`COMMAND_ENV`)."""
    from ipp import plugins

    return {"code_version": version, "git_sha": git_sha(), "plugin_versions": plugins.code_versions(),
            "versions": versions(), **numeric_provenance(), "machine": machine(),
            "command": os.environ.get(COMMAND_ENV)}
