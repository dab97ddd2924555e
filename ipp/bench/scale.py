"""Scale curve of ``python -m ipp.bench --full``: every stage of a trial on scenes (tank, airliner) of growing
size and on each map backend that fits (``dense`` up to ``--dense-limit`` facets, ``lowrank`` at every size),
each stage in its own process (wall time and peak RSS), the growth of each cost with F (log-log slopes per
scene and backend), a memory projection of the dense backend, and the low-rank map's Tr(P) and RMSE against
the dense one's on the same coverage flight where both fit (stage ``compare``).

A row is (scene, size, map, prior): ``dense`` rows use the paper's mGP prior (geodesics: exact MMP up to
``--exact-limit``, above it the heat method where ``geodesic.method=auto`` takes it, a graph stand-in
where auto would still take exact); ``lowrank`` rows use ``--lowrank-prior`` (default ``lbmatern``, exact in
the Laplace–Beltrami basis). The scene is built once per size (its build time is the row's ``scene_s``) and
handed to the stage children pickled; rows of one size share its ESDF, library and yaw table (measured in
the first row, marked ``shared`` in the others)."""


from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from ipp.bench import once
from ipp.bench.scale_report import cell, stage_value
from ipp.bench.stages import NOT_FAILED, SCALE_STAGES, make_scene, scene_file

_WORLD = ("prior", "library", "yaw_table")
NEEDS = {"prior": ("geodesics",), "library": ("esdf",), "yaw_table": ("esdf",), "objective": _WORLD,
         "replan": _WORLD, "trial": _WORLD, "profile": _WORLD, "compare": ("library", "yaw_table")}
"""Stages a stage reads from the size's cache: if one did not finish, the stage is skipped."""
SHARED_STAGES = ("esdf", "library", "yaw_table")
"""Stages that do not depend on the map backend: measured in the first row of a size, shared by the others."""


def _child_env() -> dict:
    """The environment of a stage child: one BLAS/OpenMP thread, and this checkout's ``ipp`` first."""
    import os

    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    root = str(Path(__file__).resolve().parents[2])  # the checkout holding ipp/
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [root, env.get("PYTHONPATH")]))
    return env


def run_stage(stage: str, size: int, cache: str, options, scene: str = "tank", map_kind: str = "dense",
              prior: str = "mgp") -> dict:
    """Run ``stage`` for the ``size``-facet ``scene`` row (``map_kind``, ``prior``) in a fresh interpreter (so
    its peak RSS is its own); a child that raises, is killed (e.g. by the OOM killer) or exits without a
    result is reported, not raised."""
    import subprocess

    result = Path(cache) / f"_{stage}-{map_kind}-{prior}.json"
    command = [sys.executable, "-m", "ipp.bench", "--stage", stage, "--facets", str(size), "--cache", cache,
               "--result", str(result), "--trial-budget", str(options.trial_budget),
               "--exact-limit", str(options.exact_limit), "--repeats", str(options.repeats), "--scene", scene,
               "--map", map_kind, "--prior", prior, "--dense-limit", str(options.dense_limit),
               "--planning", options.planning]
    done = subprocess.run(command, capture_output=True, text=True, env=_child_env(), check=False)
    if result.exists():
        return json.loads(result.read_text())
    tail = "".join(f": {line}" for line in done.stderr.strip().splitlines()[-3:])
    if done.returncode < 0:
        likely = " (SIGKILL: out of memory?)" if done.returncode == -9 else ""
        return {"status": "killed", "error": f"signal {-done.returncode}{likely}{tail}"}
    return {"status": "failed", "error": f"exit status {done.returncode} without a result{tail}"}


def not_applicable(stage: str, facets: int, map_kind: str, prior: str, options) -> str | None:
    """Why ``stage`` does not apply to a row (its ``n/a`` note), or None: only dense mGP reads F×F geodesics;
    only a low-rank row within the dense limit has a dense map to compare with."""
    from ipp.map.dense import MAX_FACETS

    if stage == "geodesics" and (map_kind, prior) != ("dense", "mgp"):
        return f"map={map_kind} prior={prior} reads no F×F geodesics"
    if stage == "compare" and (map_kind == "dense" or facets > min(options.dense_limit, MAX_FACETS)):
        return "needs a low-rank row within the dense limit"
    return None


def lowrank_available() -> bool:
    """Whether the low-rank backend (``ipp.map.lowrank``) is installed in this checkout."""
    import importlib.util

    return importlib.util.find_spec("ipp.map.lowrank") is not None


def row_kinds(facets: int, options) -> list[tuple[str, str]]:
    """The (map, prior) rows of a size: dense mGP within the dense limit, low-rank ``--lowrank-prior`` at
    every size (when ``--maps`` asks for it and the backend exists)."""
    from ipp.map.dense import MAX_FACETS

    kinds = []
    if "dense" in options.maps and facets <= min(options.dense_limit, MAX_FACETS):
        kinds.append(("dense", "mgp"))
    if "lowrank" in options.maps and lowrank_available():
        kinds += [("lowrank", prior) for prior in options.lowrank_priors]
    return kinds


def scale_rows(scene_name: str, size: int, options) -> list[dict]:
    """Every stage of every (map, prior) row of the ``size``-facet ``scene_name``, one child each, sharing a
    temporary cache (removed after; the user's cache is never read or written). Prints a line per stage
    as it finishes."""
    import pickle

    scene_s, scene = once(lambda: make_scene(scene_name, size))
    rows, shared = [], {}
    with tempfile.TemporaryDirectory(prefix=f"ipp-bench-{scene_name}-{size}-") as cache:
        with open(scene_file(cache), "wb") as handle:
            pickle.dump(scene, handle)
        for map_kind, prior in row_kinds(scene.n_facets, options):
            row = {"scene": scene_name, "size": size, "facets": scene.n_facets, "mapped": int(scene.mapped.sum()),
                   "map": map_kind, "prior": prior, "scene_s": scene_s, "stages": {},
                   "planning": options.planning if map_kind == "lowrank" else "full"}
            for stage in SCALE_STAGES:
                missing = [need for need in NEEDS.get(stage, ())
                           if row["stages"][need]["status"] not in NOT_FAILED]
                note = not_applicable(stage, scene.n_facets, map_kind, prior, options)
                if note:
                    entry = {"status": "n/a", "error": note}
                elif missing:
                    entry = {"status": "skipped", "error": f"needs {', '.join(missing)}"}
                elif stage in shared:
                    entry = {**shared[stage], "status": "shared", "measured": shared[stage]}
                else:
                    entry = run_stage(stage, size, cache, options, scene_name, map_kind, prior)
                    if stage in SHARED_STAGES and entry["status"] == "ok":
                        shared[stage] = entry
                row["stages"][stage] = entry
                peak = (f"   peak {entry['peak_mb']:.0f} MB" if entry["status"] == "ok"
                        else f"   {entry.get('error', '')}")
                print(f"  [{scene_name} {scene.n_facets} {map_kind} {prior}] {stage:<10} {cell(entry):>10}{peak}",
                      flush=True)
            geodesics = row["stages"]["geodesics"]
            row.update(geodesic_stand_in=geodesics.get("stand_in"),
                       geodesic_per_source_s=geodesics.get("per_source_s"),
                       geodesic_extrapolated_s=geodesics.get("extrapolated_s"), geodesic_s=geodesics.get("measured_s"))
            rows.append(row)
        sizes = cache_sizes(cache)
        for row in rows:
            row["cache_mb"] = sizes  # every entry the size's rows wrote, per kind (the rows share the cache)
    return rows


def cache_sizes(cache: str) -> dict[str, float]:
    """MB on disk per cache kind (sub-folder) of ``cache``: the size of each precomputation's entries."""
    return {folder.name: sum(f.stat().st_size for f in folder.glob("*.npz")) / 1e6
            for folder in sorted(Path(cache).iterdir()) if folder.is_dir()}


def scale_row(size: int, options) -> dict:
    """The first row of :func:`scale_rows` for the tank (dense mGP where it fits)."""
    return scale_rows("tank", size, options)[0]


SLOPES = {"geodesics (extrapolated)": ("geodesics", "extrapolated_s"), "geodesics (measured)":
          ("geodesics", "measured_s"), "prior": ("prior", "time_s"), "esdf": ("esdf", "time_s"),
          "library": ("library", "time_s"), "yaw_table": ("yaw_table", "time_s"), "P W P": ("objective", "setup_s"),
          "fast gain": ("objective", "fast_s"), "sequential Kalman": ("objective", "reference_s"),
          "replan": ("replan", "time_s"), "trial": ("trial", "time_s")}


def slopes(rows: list[dict]) -> dict:
    """Log-log slope of each cost (:data:`SLOPES`, and every stage's peak MB) against F: a least-squares fit
    of log cost on log F over every size where it was measured (cost ∝ F^slope), with the facet range."""
    keys = {**SLOPES, **{f"{stage} peak MB": (stage, "peak_mb") for stage in SCALE_STAGES}}
    out = {}
    for name, (stage, key) in keys.items():
        points = sorted((row["facets"], stage_value(row, stage, key)) for row in rows if stage_value(row, stage, key))
        if len(points) >= 2 and points[-1][0] > points[0][0]:
            f, c = np.log(np.array(points, dtype=float)).T
            out[name] = {"slope": float(np.polyfit(f, c, 1)[0]), "from_facets": points[0][0],
                         "to_facets": points[-1][0], "sizes": len(points)}
    return out


def series_slopes(rows: list[dict]) -> dict:
    """:func:`slopes` per series ``"scene/map/prior"`` (rows of one scene, backend and prior)."""
    groups: dict[str, list[dict]] = {}
    for row in rows:
        groups.setdefault(f"{row.get('scene', 'tank')}/{row.get('map', 'dense')}/{row.get('prior', 'mgp')}",
                          []).append(row)
    return {name: slopes(members) for name, members in groups.items()}


def memory_fit(rows: list[dict], limit_gb: float) -> dict:
    """Per stage, peak RSS (MB) fitted as ``a + b F²`` (least squares over the sizes) and the largest F whose
    peak fits ``limit_gb``; ``binding`` is the stage that runs out first (usually ``largest_stage``, the
    largest peak at the largest size measured), ``largest_facets`` its F."""
    limit = limit_gb * 1024
    fits = {}
    for stage in SCALE_STAGES:
        points = np.array([(row["facets"], stage_value(row, stage, "peak_mb")) for row in rows
                           if stage_value(row, stage, "peak_mb")], dtype=float).reshape(-1, 2)
        if len(np.unique(points[:, 0])) < 2:
            continue
        (a, b), *_ = np.linalg.lstsq(np.column_stack([np.ones(len(points)), points[:, 0] ** 2]), points[:, 1],
                                     rcond=None)
        largest = float(np.sqrt((limit - a) / b)) if b > 0 and limit > a else None
        fits[stage] = {"a_mb": float(a), "b_mb_per_facet2": float(b), "largest_facets": largest}
    bounded = {stage: fit["largest_facets"] for stage, fit in fits.items() if fit["largest_facets"]}
    binding = min(bounded, key=bounded.get) if bounded else None
    last = max(rows, key=lambda row: row["facets"]) if rows else {"stages": {}}
    peaks = {stage: stage_value(last, stage, "peak_mb") or 0.0 for stage in last["stages"]}
    return {"limit_gb": limit_gb, "stages": fits, "binding": binding, "largest_facets": bounded.get(binding),
            "largest_stage": max(peaks, key=peaks.get) if peaks else None}


def scale(options, on_row=None) -> dict:
    """The scale curve: :func:`scale_row` per size, then slopes and the memory fit; ``on_row(partial)`` is
    called after each size (to save progress on runs of hours)."""
    out = {"sizes": list(options.sizes), "scenes": list(options.scenes), "maps": list(options.maps),
           "trial_budget": options.trial_budget, "exact_limit": options.exact_limit,
           "dense_limit": options.dense_limit, "lowrank_available": lowrank_available(),
           "rows": [], "slopes": {}, "series_slopes": {}, "memory_fit": {}, "failures": []}
    for scene_name in options.scenes:
        for size in options.sizes:
            out["rows"] += scale_rows(scene_name, size, options)
            dense_tank = [row for row in out["rows"] if row["map"] == "dense" and row["scene"] == scene_name]
            out["slopes"] = slopes([row for row in out["rows"] if row["map"] == "dense" and row["scene"] == "tank"])
            out["series_slopes"] = series_slopes(out["rows"])
            out["memory_fit"] = memory_fit(dense_tank, options.memory_gb)
            out["failures"] = [{"scene": row["scene"], "size": row["size"], "facets": row["facets"],
                                "map": row["map"], "stage": stage, "status": entry["status"],
                                "error": entry.get("error", "")} for row in out["rows"]
                               for stage, entry in row["stages"].items() if entry["status"] not in NOT_FAILED]
            if on_row is not None:
                on_row(out)
    return out
