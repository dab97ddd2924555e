"""Benchmarks: ``python -m ipp.bench --out DIR`` prints timings side by side and writes ``DIR/bench.json``.

Timings are medians over repeats (machines here are noisy); cold precomputations run once into a fresh
temporary cache. Nothing here is a test: the numbers are for the closing notes and the README.

``--full`` adds the scale curve (key ``scale``): on tanks of ``--sizes`` facets, the wall time and peak RSS of
every stage of a trial (geodesics, mGP prior, ESDF, library, yaw table, objective, replan, trial, a profile
of the trial), each stage in a fresh child process (``--stage``, internal) sharing the size's temporary
cache; the log-log growth of each cost with F, and a fit of peak memory as a + b·F². Exact geodesics above
``--exact-limit`` facets would take hours (~F^2.6): they are timed on 24 sources and extrapolated, and the
later stages run on a graph stand-in (:func:`ipp.bench.stand_in.stand_in_distances`) stored in the temporary
cache only.

Modules: :mod:`ipp.bench.quick` (the default run), :mod:`ipp.bench.scale` (``--full``: the rows and their
child processes), :mod:`ipp.bench.stages` (what each child measures), :mod:`ipp.bench.stand_in` (the graph
stand-in for d_g), :mod:`ipp.bench.scale_report` (the tables), :mod:`ipp.bench.heat_errors` (``--geodesics``),
:mod:`ipp.bench.workload` (the trajectories and the sequential references both time the fast gain on),
:mod:`ipp.bench.lowrank` (``python -m ipp.bench.lowrank``), :mod:`ipp.bench.cli` (the command); here, the timing
helpers they share.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def one_blas_thread() -> threadpool_limits:
    """A context with every BLAS at one thread, as in the sweep's workers. threadpoolctl limits only the
    libraries already loaded, and scipy brings its own OpenBLAS (apart from numpy's) with ``scipy.linalg``:
    imported later, scipy's LAPACK would run on every core and the fast gain would be timed on two."""
    import scipy.linalg  # noqa: F401

    return threadpool_limits(limits=1)


def median_time(function, repeats: int) -> float:
    """Median wall time in seconds of ``repeats`` calls of ``function()``."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def interleaved_times(functions: dict, rounds: int) -> dict[str, np.ndarray]:
    """Wall times (rounds,) of each of ``functions`` (name → callable), all called in turn in every round:
    a slow spell of a noisy machine then hits every side alike, and per-round ratios cancel it."""
    times = {name: [] for name in functions}
    for _ in range(rounds):
        for name, function in functions.items():
            started = time.perf_counter()
            function()
            times[name].append(time.perf_counter() - started)
    return {name: np.array(values) for name, values in times.items()}


def max_relative_difference(values, references) -> float:
    """Largest ``|value − reference| / |reference|`` over pairs (a zero reference divides by the smallest
    normal float instead, so a non-zero value against it is not hidden)."""
    tiny = np.finfo(float).tiny
    return max((abs(a - b) / max(abs(b), tiny) for a, b in zip(values, references, strict=True)), default=0.0)


def once(function) -> tuple[float, object]:
    started = time.perf_counter()
    result = function()
    return time.perf_counter() - started, result


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` to ``path`` atomically (a temporary beside it, then a rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(data, indent=2))
    temporary.replace(path)
