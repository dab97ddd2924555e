"""The scale curve's tables (:func:`report_scale`): times, peak memory, per-stage details, profile shares,
slopes, the memory projection and failures, printed from the result :func:`ipp.bench.scale.scale` returns
(plotting and printing apart from running)."""

from __future__ import annotations

from ipp.bench.stages import PROFILE_GROUPS, SCALE_STAGES


def duration(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    if seconds < 1:
        return f"{seconds * 1e3:.1f} ms" if seconds < 0.01 else f"{seconds * 1e3:.0f} ms"
    if seconds < 120:
        return f"{seconds:.1f} s"
    return f"{seconds / 60:.1f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def _status(entry: dict) -> str:
    """What a table shows for a stage that did not finish: FAILED, KILLED, skipped or n/a."""
    status = entry.get("status", "-")
    return status if status in ("skipped", "n/a") else status.upper()


def cell(entry: dict) -> str:
    """A stage's time, ``*`` if extrapolated, ``=`` if shared with the size's first row, or its status."""
    if entry.get("status") not in ("ok", "shared"):
        return _status(entry)
    mark = "*" if entry.get("extrapolated") else "=" if entry.get("status") == "shared" else ""
    return duration(entry.get("time_s")) + mark


def _megabytes(entry: dict) -> str:
    return f"{entry['peak_mb']:.0f}" if entry.get("status") in ("ok", "shared") else _status(entry)


def table(title: str, columns: list[tuple[str, int]], rows: list[list[str]]) -> None:
    print(title)
    print("".join(f"{name:>{width}}" for name, width in columns))
    for row in rows:
        print("".join(f"{cell:>{width}}" for cell, (_, width) in zip(row, columns, strict=True)))


def stage_value(row: dict, stage: str, key: str):
    entry = row["stages"].get(stage, {})
    return entry.get(key) if entry.get("status") in ("ok", "shared") else None


def report_scale(result: dict) -> None:
    """Print the scale curve: times, peak memory, geodesic extrapolation, objective, replan and trial
    details, profile shares, slopes, memory projection and failures."""
    rows = result["rows"]
    head = [("scene", 9), ("facets", 8), ("map", 8), ("prior", 9)]
    lead = [[row.get("scene", "tank"), str(row["facets"]), row.get("map", "dense"), row.get("prior", "mgp")]
            for row in rows]
    names = {"objective": "gain"}
    table(f"scale curve (one process per stage, 1 BLAS thread; trials of {result['trial_budget']:g} s); wall time",
           head + [("scene", 9)] + [(names.get(s, s), 11) for s in SCALE_STAGES],
           [lead[i] + [duration(row.get("scene_s"))] + [cell(row["stages"][s]) for s in SCALE_STAGES]
            for i, row in enumerate(rows)])
    print("  * extrapolated (geodesics: exact MMP from a sample of sources × F); = shared with the size's first row")
    if any(row["geodesic_stand_in"] for row in rows):
        print(f"  above {result['exact_limit']} facets where geodesic.method=auto takes exact MMP, the later stages"
              " ran on a graph stand-in for d_g (geodesic_stand_in), not on exact geodesics")
    printed = set()
    for row in rows:
        size = (row.get("scene", "tank"), row["facets"])
        if row.get("cache_mb") and size not in printed:
            printed.add(size)
            print(f"  cache entries, {size[0]} {size[1]} facets (MB): "
                  + ", ".join(f"{kind} {mb:.1f}" for kind, mb in row["cache_mb"].items()))
    if not result.get("lowrank_available", True):
        print("  map=lowrank: ipp.map.lowrank is not in this checkout, no low-rank rows")
    table("peak RSS per stage (MB; each stage alone in a fresh process, imports included)",
           head + [(names.get(s, s), 11) for s in SCALE_STAGES],
           [lead[i] + [_megabytes(row["stages"][s]) for s in SCALE_STAGES] for i, row in enumerate(rows)])
    _report_details(rows, head, lead)
    span = None

    def growth_of(name: str, entry: dict) -> str:  # the facet range where it differs from the whole curve's
        other = (entry["from_facets"], entry["to_facets"])
        return f"{name} ∝ F^{entry['slope']:.1f}" + (f" ({other[0]}–{other[1]})" if other != span else "")

    for series, fitted in (result.get("series_slopes") or {"tank/dense/mgp": result["slopes"]}).items():
        members = [row["facets"] for row in rows
                   if f"{row.get('scene', 'tank')}/{row.get('map', 'dense')}/{row.get('prior', 'mgp')}" == series]
        span = (min(members), max(members)) if members else None
        growth = [growth_of(name, entry) for name, entry in fitted.items() if "peak" not in name]
        print(f"growth with F, {series} (log-log least-squares slope): " + (", ".join(growth) or "needs two sizes"))
    fit = result["memory_fit"]
    if fit.get("largest_facets"):
        stage = fit["stages"][fit["binding"]]
        print(f"largest tank in {fit['limit_gb']:g} GB ≈ {fit['largest_facets']:.0f} facets (peak stage: "
              f"{fit['binding']}, fitted {stage['a_mb']:.0f} MB + {stage['b_mb_per_facet2'] * 1e6:.2f} MB × (F/1000)²;"
              f" largest peak measured: {fit['largest_stage']})")
    else:
        print(f"largest tank in {fit.get('limit_gb', 24):g} GB: not projected (needs peaks growing with F at two "
              "sizes)")
    for failure in result["failures"]:
        print(f"  {failure.get('scene', 'tank')} {failure['facets']} facets {failure.get('map', 'dense')}, "
              f"{failure['stage']}: {failure['status']}: {failure['error']}")


def _report_details(rows: list[dict], head: list, lead: list) -> None:
    """The per-stage detail tables of :func:`report_scale`."""
    def stage(row, name, key, form=duration):
        value = stage_value(row, name, key)
        return "-" if value is None else form(value)

    def error(row):
        measured, extrapolated = row["geodesic_s"], row["geodesic_extrapolated_s"]
        return f"{extrapolated / measured - 1:+.0%}" if measured and extrapolated else "-"

    table("geodesics: exact MMP per source, extrapolated to all F sources, and measured in full; the heat "
           "method per source (with its factorisation) and in full", head + [
        ("per source", 12), ("extrapolated", 14), ("measured", 11), ("error", 8), ("heat/src", 10),
        ("heat full", 11), ("stand-in", 10)],
        [lead[i] + [stage(row, "geodesics", "per_source_s"), stage(row, "geodesics", "extrapolated_s"),
                    stage(row, "geodesics", "measured_s"), error(row), stage(row, "geodesics", "heat_per_source_s"),
                    stage(row, "geodesics", "heat_s"), "yes" if row["geodesic_stand_in"] else "no"]
         for i, row in enumerate(rows)])
    table("objective (per evaluation), replan (P W P formed before) and trial", head + [
        ("P W P", 10), ("fast gain", 11), ("Kalman", 10), ("speedup", 9), ("max rel", 9), ("replan", 10),
        ("greedy", 10), ("CMA-ES", 10), ("evals", 7), ("trial", 10), ("images", 8), ("replans", 8)],
        [lead[i] + [stage(row, "objective", "setup_s"), stage(row, "objective", "fast_s"),
                    stage(row, "objective", "reference_s"), stage(row, "objective", "speedup", "{:.0f}x".format),
                    stage(row, "objective", "max_rel_diff", "{:.0e}".format), stage(row, "replan", "time_s"),
                    stage(row, "replan", "greedy_s"), stage(row, "replan", "cmaes_s"),
                    stage(row, "replan", "evaluations", str), stage(row, "trial", "time_s"),
                    stage(row, "trial", "images", str), stage(row, "trial", "replans", str)]
         for i, row in enumerate(rows)])
    table("low-rank vs dense, same prior, same coverage flight (stage compare)", head + [
        ("max |ΔTr|/Tr", 14), ("final", 10), ("max |ΔRMSE|", 13), ("final", 10), ("low-rank", 10), ("dense", 10)],
        [lead[i] + [stage(row, "compare", "max_trace_rel_diff", "{:.1e}".format),
                    stage(row, "compare", "final_trace_rel_diff", "{:.1e}".format),
                    stage(row, "compare", "max_rmse_diff", "{:.1e}".format),
                    stage(row, "compare", "final_rmse_diff", "{:+.1e}".format), stage(row, "compare", "time_s"),
                    stage(row, "compare", "dense_s")] for i, row in enumerate(rows)])
    groups = (*PROFILE_GROUPS, "cmaes", "other")
    table("where a trial's time goes (cProfile shares of run_mission)", head + [(g, 13) for g in groups],
           [lead[i] + [stage(row, "profile", "shares", lambda shares, g=g: f"{shares[g]:.0%}") for g in groups]
            for i, row in enumerate(rows)])
