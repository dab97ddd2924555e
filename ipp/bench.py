"""Benchmarks: ``python -m ipp.bench --out DIR`` prints timings side by side and writes ``DIR/bench.json``.

Timings are medians over repeats (machines here are noisy); cold precomputations run once into a fresh
temporary cache. Nothing here is a test: the numbers are for the closing notes and the README.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits


def median_time(function, repeats: int) -> float:
    """Median wall time in seconds of ``repeats`` calls of ``function()``."""
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return float(np.median(times))


def once(function) -> tuple[float, object]:
    started = time.perf_counter()
    result = function()
    return time.perf_counter() - started, result


def foundation(facets: int, repeats: int) -> dict:
    """Tank geodesics + mGP prior cold and from cache; one 300-facet fusion into the tank map."""
    from ipp.geodesic import facet_distances
    from ipp.mapping import GaussianMap
    from ipp.priors import mgp
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=facets)
    with tempfile.TemporaryDirectory() as cache:
        geodesic_cold, _ = once(lambda: facet_distances(scene, cache=cache))
        prior_cold, prior = once(lambda: mgp(scene, cache=cache))
        geodesic_cached = median_time(lambda: facet_distances(scene, cache=cache), repeats)
        prior_cached = median_time(lambda: mgp(scene, cache=cache), repeats)
    rng = np.random.default_rng(0)
    base = GaussianMap.from_prior(prior, scene.mapped)
    facets_seen = rng.choice(scene.n_facets, 300, replace=False)
    values, noise = rng.uniform(0, 1, 300), rng.uniform(0.0165, 0.04, 300)
    maps = [base.copy() for _ in range(repeats)]
    fuse = median_time(lambda: maps.pop().fuse(facets_seen, values, noise), repeats)
    return {
        "facets": scene.n_facets,
        "geodesic_cold_s": geodesic_cold,
        "geodesic_cached_s": geodesic_cached,
        "mgp_cold_s": prior_cold,
        "mgp_cached_s": prior_cached,
        "fuse_300_s": fuse,
        "mgp_min_eigenvalue": prior.min_eigenvalue,
        "mgp_correction": prior.correction,
    }


def report(results: dict) -> None:
    f = results["foundation"]
    print(f"tank, {f['facets']} facets")
    print(f"  geodesics   cold {f['geodesic_cold_s']:8.2f} s   cached {f['geodesic_cached_s'] * 1e3:8.1f} ms   "
          f"ratio {f['geodesic_cold_s'] / f['geodesic_cached_s']:8.0f}x")
    print(f"  mGP prior   cold {f['mgp_cold_s']:8.2f} s   cached {f['mgp_cached_s'] * 1e3:8.1f} ms   "
          f"ratio {f['mgp_cold_s'] / f['mgp_cached_s']:8.0f}x   (after the geodesics)")
    print(f"  fuse 300 facets into the map: {f['fuse_300_s'] * 1e3:.1f} ms (median)")
    print(f"  mGP min eigenvalue before repair {f['mgp_min_eigenvalue']:.3e}, correction {f['mgp_correction']:.3e}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipp.bench", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/bench"), help="folder for bench.json")
    parser.add_argument("--facets", type=int, default=2190, help="tank facet count")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per timed step (median)")
    args = parser.parse_args(argv)
    with threadpool_limits(limits=1):  # as in the sweep's workers; oversubscribed BLAS threads spin
        results = _run(args)
    report(results)
    args.out.mkdir(parents=True, exist_ok=True)
    temporary = args.out / "bench.json.tmp"
    temporary.write_text(json.dumps(results, indent=2))
    temporary.replace(args.out / "bench.json")
    print(f"wrote {args.out / 'bench.json'}")
    return 0


def _run(args) -> dict:
    return {
        "machine": {"python": platform.python_version(), "processor": platform.machine(),
                    "numpy": np.__version__},
        "foundation": foundation(args.facets, args.repeats),
    }


if __name__ == "__main__":
    sys.exit(main())
