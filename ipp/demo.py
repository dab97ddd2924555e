"""One-scene demo of the mapping half of the paper: the tank, a heat field, the mGP prior, Kalman fusion.

A camera orbits the tank on a fixed spiral of viewpoints (8 azimuths at 10 m from the axis, heights 4 to
24 m: the authors' viewpoint lattice) and every reading is fused into the map; the command prints Tr(P)
and RMSE after each one and writes ``demo.csv`` and ``demo.png``. Planners come with the sweep.

    python -m ipp.demo --out results/demo
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from ipp.fields import heat
from ipp.mapping import GaussianMap
from ipp.priors import mgp
from ipp.scenes import cylinder_tank
from ipp.sensors import Camera


def spiral_poses(radius: float = 10.0, heights=(4, 8, 12, 16, 20, 24), azimuths: int = 8) -> np.ndarray:
    """(len(heights)·azimuths, 4) poses on a spiral around the z axis, each facing the axis."""
    steps = np.arange(len(heights) * azimuths)
    angle = 2 * np.pi * steps / azimuths
    height = np.repeat(np.asarray(heights, dtype=float), azimuths)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle), height, angle + np.pi])


def run(out: Path, seed: int, facets: int) -> list[dict]:
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    scene = cylinder_tank(facets=facets)
    streams = np.random.SeedSequence(seed).spawn(2)
    truth = heat(scene, np.random.default_rng(streams[0]))
    prior = mgp(scene)
    print(f"{scene.name}: {scene.n_facets} facets; prior ready in {time.perf_counter() - started:.1f} s "
          f"(min eigenvalue {prior.min_eigenvalue:.2e}, PSD correction {prior.correction:.2e})")
    gmap = GaussianMap.from_prior(prior, scene.mapped)
    camera, noise = Camera(), np.random.default_rng(streams[1])
    rows = [{"step": 0, "seen": 0, "trace": gmap.trace(), "rmse": gmap.rmse(truth), "nll": gmap.nll(truth)}]
    for step, pose in enumerate(spiral_poses(), start=1):
        reading = camera.measure(scene, truth, pose, noise)
        gmap.fuse(reading.facets, reading.values, reading.variances)
        rows.append({"step": step, "seen": len(reading), "trace": gmap.trace(), "rmse": gmap.rmse(truth),
                     "nll": gmap.nll(truth)})
    print(f"{'step':>4} {'seen':>5} {'Tr(P)':>9} {'RMSE':>7}")
    shown = rows[:: max(1, len(rows) // 12)]
    for row in shown if shown[-1] is rows[-1] else [*shown, rows[-1]]:
        print(f"{row['step']:>4} {row['seen']:>5} {row['trace']:>9.2f} {row['rmse']:>7.4f}")
    _write(out, rows)
    print(f"wrote {out / 'demo.csv'} and {out / 'demo.png'} in {time.perf_counter() - started:.1f} s")
    return rows


def _write(out: Path, rows: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    table = pd.DataFrame(rows)
    table.to_csv(out / "demo.csv.tmp", index=False)
    Path(out / "demo.csv.tmp").replace(out / "demo.csv")
    figure, axes = plt.subplots(1, 2, figsize=(6.5, 2.6), constrained_layout=True)
    for axis, column, label in zip(axes, ("trace", "rmse"), ("Tr(P) over mapped facets", "RMSE"), strict=True):
        axis.plot(table["step"], table[column], marker=".")
        axis.set_xlabel("measurement")
        axis.set_ylabel(label)
    figure.savefig(out / "demo.png", dpi=150)
    plt.close(figure)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipp.demo", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("results/demo"), help="output folder")
    parser.add_argument("--seed", type=int, default=0, help="seed of the field and the noise")
    parser.add_argument("--facets", type=int, default=2190, help="tank facet count (paper: 2190)")
    args = parser.parse_args(argv)
    try:
        run(args.out, args.seed, args.facets)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
