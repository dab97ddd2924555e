"""Geodesics at scale: the heat method against exact MMP and the cylinder's closed form
(``python -m ipp.bench --geodesics``)."""

from __future__ import annotations

import numpy as np

from ipp.bench import once
from ipp.bench.scale_report import duration, table

HEAT_ERROR_SOURCES = 100  # random source facets per mesh: rows of both methods to every facet


def _relative(approx: np.ndarray, reference: np.ndarray) -> dict:
    """Mean and max of |approx − reference| / reference over pairs with reference > 0 (not the source)."""
    keep = reference > 0
    error = np.abs(approx[keep] - reference[keep]) / reference[keep]
    return {"pairs": int(keep.sum()), "mean": float(error.mean()), "max": float(error.max()),
            "p99": float(np.quantile(error, 0.99))}


def cylinder_side_pairs(scene, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Side facets of a ``cylinder_tank`` and the smooth cylinder's distance between the centres ``sources``
    and them, hypot(r·Δθ, Δz), with a mask of the pairs where that unrolled segment is the true geodesic
    (shorter than 0.9 × any path over a rim: tests/test_geodesic.py derives the bound).

    Returns: side (S',) facet ids, unrolled (len(sources), S') metres with NaN where not the geodesic."""
    radius, height = scene.info["radius"], scene.info["height"]
    centres = scene.centers
    z = centres[:, 2]
    side = np.flatnonzero((np.abs(scene.normals[:, 2]) < 0.2) & (z > 0) & (z < height))
    theta = np.arctan2(centres[:, 1], centres[:, 0])
    dtheta = np.abs(theta[sources, None] - theta[None, side])
    dtheta = np.minimum(dtheta, 2 * np.pi - dtheta)
    unrolled = np.hypot(radius * dtheta, z[sources, None] - z[None, side])
    via_caps = np.minimum(z[sources, None] + z[None, side], 2 * height - z[sources, None] - z[None, side])
    return side, np.where(unrolled < 0.9 * via_caps, unrolled, np.nan)


def heat_errors(sizes=(2190, 8000), airliner_facets: int = 3616, n_sources: int = HEAT_ERROR_SOURCES) -> dict:
    """Relative error of ``geodesic.method=heat`` against exact MMP (tank and airliner at the paper's
    sizes) and of both against the cylinder's closed form on the tank's side, from ``n_sources`` random
    facets (seed 0) to every facet; per-source times of both methods (one process)."""
    from ipp.geodesic import distances_from
    from ipp.scenes import airliner, cylinder_tank

    out = {"n_sources": n_sources, "meshes": []}
    scenes = [("tank", cylinder_tank(facets=size)) for size in sizes] + [("airliner", airliner(facets=airliner_facets))]
    for name, scene in scenes:
        sources = np.random.default_rng(0).choice(scene.n_facets, n_sources, replace=False)
        heat_s, heat = once(lambda s=scene, src=sources: distances_from(s, src, method="heat"))
        row = {"scene": name, "facets": scene.n_facets, "heat_per_source_s": heat_s / n_sources}
        exact_sources = sources if scene.n_facets <= 4000 else sources[:20]  # MMP: 0.1–1 s per source
        exact_s, exact = once(lambda s=scene, src=exact_sources: distances_from(s, src, method="exact"))
        row["exact_per_source_s"] = exact_s / len(exact_sources)
        row["heat_vs_exact"] = _relative(heat[:len(exact_sources)], exact)
        if name == "tank":
            side, unrolled = cylinder_side_pairs(scene, exact_sources)
            keep = np.isfinite(unrolled)
            row["heat_vs_cylinder"] = _relative(heat[:len(exact_sources)][:, side][keep], unrolled[keep])
            row["exact_vs_cylinder"] = _relative(exact[:, side][keep], unrolled[keep])
        out["meshes"].append(row)
        print(f"  {name} {scene.n_facets}: " + ", ".join(
            f"{key} mean {row[key]['mean']:.2%} max {row[key]['max']:.2%}" for key in
            ("heat_vs_exact", "heat_vs_cylinder", "exact_vs_cylinder") if key in row)
            + f"; per source: heat {row['heat_per_source_s'] * 1e3:.1f} ms, "
            f"exact {row['exact_per_source_s'] * 1e3:.0f} ms",
            flush=True)
    return out


def report_heat_errors(result: dict) -> None:
    """Print :func:`heat_errors` as a table."""
    rows = []
    for row in result["meshes"]:
        cells = [row["scene"], str(row["facets"])]
        for key in ("heat_vs_exact", "heat_vs_cylinder", "exact_vs_cylinder"):
            entry = row.get(key)
            cells += ["-", "-"] if entry is None else [f"{entry['mean']:.2%}", f"{entry['max']:.2%}"]
        cells += [f"{row['heat_per_source_s'] * 1e3:.1f} ms", duration(row["exact_per_source_s"])]
        rows.append(cells)
    table(f"geodesics: heat method vs exact MMP and the cylinder's closed form ({result['n_sources']} sources,"
           " relative error)", [("scene", 9), ("facets", 8), ("heat/MMP mean", 15), ("max", 8),
                                ("heat/cyl mean", 15), ("max", 8), ("MMP/cyl mean", 14), ("max", 8),
                                ("heat/src", 10), ("MMP/src", 10)], rows)
