"""``python -m ipp.bench.lowrank``: the low-rank map's targets (issue 14, item 6), one child process per case.

- ``ratio``: the 2190-facet tank, one ipp trial (mGP prior, 120 s, the sweep's settings) with ``map=dense`` and
  with ``map=lowrank`` (its defaults: rank rule, Nyström on landmarks, proxy planning), ``--repeats`` times
  each, medians side by side;
- ``large``: the ``--facets`` airliner (100k) with ``map=lowrank prior=lbmatern`` (proxy planning): cold
  start per stage (basis + prior, ESDF, library, best-yaw table) in an empty cache, one 120 s ipp trial, peak RSS;
- ``mgp16k``: the 16k-facet tank with the mGP prior in the low-rank map (landmark geodesics by the heat method,
  Nyström): its cold start;
- ``variance``: the per-image variance of the low-rank map (row norms of Φ R, F = ``--facets``, K = 704 as on the
  100k airliner) by a general matrix product against the triangular one the map uses, interleaved rounds,
  medians and their ratio;
- ``proxy``: ``--trials`` ipp trials on the ``--proxy-facets`` tank (``map=lowrank prior=lbmatern``), each with
  ``map.planning=full`` and ``=proxy`` (the same field, noise and planner streams per trial, the two run side by
  side on the two cores): Tr(P) and RMSE at 30/60/90/120 s, mean and paired difference (proxy − full).

Every case runs on one BLAS thread in a fresh process with an empty temporary cache (cold), and prints a line.
Writes ``--out/lowrank.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CASES = ("ratio", "large", "mgp16k", "proxy", "variance")
CHECKPOINTS = (30.0, 60.0, 90.0, 120.0)  # s: where the proxy-vs-full curves are compared


def _prior_params(name: str) -> tuple[str, dict]:
    from omegaconf import OmegaConf

    node = OmegaConf.to_container(OmegaConf.load(Path(__file__).parents[1] / "conf" / "prior" / f"{name}.yaml"),
                                  resolve=True)  # prior=mgp: its geodesic method, auto when built alone
    return node.pop("_target_"), node


def _prior(scene, kind: str, name: str, cache: str, **settings):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from ipp.map import MapSettings, build_prior

    target, params = _prior_params(name)

    def dense():
        node = OmegaConf.create({"_target_": target, **params})
        return instantiate(node, _partial_=True)(scene=scene, cache=cache)

    return build_prior(MapSettings(kind=kind, **settings), scene, dense, target, params, cache)


def _trial(world, prior, budget: float, trial: int = 0) -> dict:
    """One ipp mission; its streams from SeedSequence([0, trial]) as the sweep's (field, prior, noise, planner)."""
    from ipp.fields import heat
    from ipp.mission import run_mission
    from ipp.planners import InformativePlanner
    from ipp.sweep import trial_streams

    streams = trial_streams(0, trial)
    truth = heat(world.scene, streams["field"])
    started = time.perf_counter()
    result = run_mission(world, InformativePlanner(), prior, truth, budget, streams["noise"], streams["planner"])
    last = result.records[-1]
    return {"trial_s": time.perf_counter() - started, "trace": last["trace"], "rmse": last["rmse"],
            "images": len(result.records), "replans": last["replan"],
            "curve": [[r["t"], r["trace"], r["rmse"]] for r in result.records]}


def _peak_gb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2


def child(case: str, kind: str, facets: int, budget: float, cache: str, planning: str | None = None,
          trial: int = 0) -> dict:
    """One measurement in this (fresh) process."""
    from ipp.planners import World
    from ipp.scenes import airliner, cylinder_tank

    timings = {}
    started = time.perf_counter()
    scene = airliner(facets=facets) if case == "large" else cylinder_tank(facets=facets)
    timings["scene_s"] = time.perf_counter() - started
    settings = {"planning": planning} if kind == "lowrank" and planning else {}  # else the map's default
    started = time.perf_counter()
    prior = _prior(scene, kind, "lbmatern" if case in ("large", "proxy") else "mgp", cache, **settings)
    timings["prior_s"] = time.perf_counter() - started
    out = {"case": case, "map": kind, "facets": scene.n_facets, **timings,
           "info": getattr(prior, "info", {"kind": "dense"})}
    if case == "mgp16k":
        return out | {"peak_rss_gb": _peak_gb()}
    from ipp.geometry import ESDF
    from ipp.sensors import Camera
    from ipp.viewpoints import build_library, build_yaw_table

    camera = Camera()
    started = time.perf_counter()
    esdf = ESDF.build(scene, directory=cache)
    out["esdf_s"] = time.perf_counter() - started
    started = time.perf_counter()
    build_library(scene, camera, esdf, directory=cache)
    out["library_s"] = time.perf_counter() - started
    started = time.perf_counter()
    build_yaw_table(scene, camera, esdf, directory=cache)
    out["yaw_table_s"] = time.perf_counter() - started
    world = World.build(scene, camera, cache=cache)  # from the entries just built
    out["cold_start_s"] = sum(out[key] for key in ("prior_s", "esdf_s", "library_s", "yaw_table_s"))
    return out | _trial(world, prior, budget, trial) | {"peak_rss_gb": _peak_gb()}


def _command(case: str, kind: str, facets: int, budget: float, cache: str, planning: str | None = None,
             trial: int = 0) -> list[str]:
    return [sys.executable, "-m", "ipp.bench.lowrank", "--child", case, "--map", kind, "--facets", str(facets),
            "--budget", str(budget), "--cache", cache, "--trial", str(trial)] + (["--planning", planning] if planning
                                                                                 else [])


def _result(done, label: str) -> dict:
    if done.returncode != 0:
        raise RuntimeError(f"bench child {label} failed: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _run_child(case: str, kind: str, facets: int, budget: float, cache: str | None = None) -> dict:
    from ipp.bench.scale import _child_env

    with tempfile.TemporaryDirectory(prefix="ipp-bench-lowrank-") as fresh:
        folder = cache or fresh
        done = subprocess.run(_command(case, kind, facets, budget, folder), capture_output=True, text=True,
                              env={**_child_env(), "IPP_CACHE_DIR": folder})
    return _result(done, f"{case} map={kind}")


def _at(curve: list, t: float, column: int) -> float:
    """The curve's value after the last image at or before ``t`` s."""
    times = np.array([row[0] for row in curve])
    return float(curve[int(np.searchsorted(times, t + 1e-9, side="right")) - 1][column])


def proxy(trials: int, facets: int, budget: float) -> dict:
    """Proxy vs full-resolution planning (module docstring): per trial both plannings at once, one per core."""
    from ipp.bench.scale import _child_env

    runs = {"full": [], "proxy": []}
    with tempfile.TemporaryDirectory(prefix="ipp-bench-proxy-") as cache:
        env = {**_child_env(), "IPP_CACHE_DIR": cache}
        _run_child("proxy", "lowrank", facets, 1.0, cache)  # warm the shared basis, ESDF and library once
        for trial in range(trials):
            children = {planning: subprocess.Popen(_command("proxy", "lowrank", facets, budget, cache, planning,
                                                            trial), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                   text=True, env=env) for planning in runs}
            for planning, process in children.items():
                stdout, stderr = process.communicate()
                done = subprocess.CompletedProcess(process.args, process.returncode, stdout, stderr)
                runs[planning].append(_result(done, f"proxy trial {trial} planning={planning}"))
            print(f"proxy: trial {trial}: " + ", ".join(
                f"{p} Tr(P) {runs[p][-1]['trace']:.1f} RMSE {runs[p][-1]['rmse']:.4f} ({runs[p][-1]['trial_s']:.0f} s)"
                for p in runs), flush=True)
    table = []
    for t in (c for c in CHECKPOINTS if c <= budget):
        row = {"t": t}
        for column, metric in ((1, "trace"), (2, "rmse")):
            values = {p: np.array([_at(run["curve"], t, column) for run in runs[p]]) for p in runs}
            difference = values["proxy"] - values["full"]
            row |= {f"{metric}_full": float(values["full"].mean()), f"{metric}_proxy": float(values["proxy"].mean()),
                    f"{metric}_diff": float(difference.mean()),
                    f"{metric}_diff_se": float(difference.std(ddof=1) / np.sqrt(len(difference)))
                    if len(difference) > 1 else float("nan")}
        table.append(row)
        print(f"proxy: t={t:.0f} s  Tr(P) full {row['trace_full']:.1f} proxy {row['trace_proxy']:.1f} "
              f"(diff {row['trace_diff']:+.1f} ± {row['trace_diff_se']:.1f} se, "
              f"{row['trace_diff'] / row['trace_full']:+.1%})"
              f"  RMSE full {row['rmse_full']:.4f} proxy {row['rmse_proxy']:.4f} (diff {row['rmse_diff']:+.4f} ± "
              f"{row['rmse_diff_se']:.4f}, {row['rmse_diff'] / row['rmse_full']:+.1%})", flush=True)
    times = {p: statistics.median(run["trial_s"] for run in runs[p]) for p in runs}
    print(f"proxy: median trial time full {times['full']:.0f} s, proxy {times['proxy']:.0f} s "
          f"(proxy / full {times['proxy'] / times['full']:.2f})", flush=True)
    return {"facets": facets, "trials": trials, "table": table, "median_trial_s": times,
            "runs": {p: [{k: v for k, v in run.items() if k != "curve"} | {"curve": run["curve"]} for run in runs[p]]
                     for p in runs}}


def ratio(repeats: int, budget: float) -> dict:
    """Dense vs low-rank ipp trials on the tank: medians of ``repeats`` (each map's cold start first, once, in a
    cache shared by its repeats, so the trials time the mission only)."""
    rows = {}
    for kind in ("dense", "lowrank"):
        with tempfile.TemporaryDirectory(prefix="ipp-bench-ratio-") as cache:
            runs = [_run_child("ratio", kind, 2190, budget, cache) for _ in range(repeats)]
        rows[kind] = {"trial_s": [run["trial_s"] for run in runs], "median_s": statistics.median(
            run["trial_s"] for run in runs), "trace": runs[0]["trace"], "rmse": runs[0]["rmse"],
            "info": runs[0]["info"], "peak_rss_gb": max(run["peak_rss_gb"] for run in runs)}
        print(f"ratio: map={kind} trials {', '.join(f'{s:.1f}' for s in rows[kind]['trial_s'])} s "
              f"(median {rows[kind]['median_s']:.1f} s), final Tr(P) {rows[kind]['trace']:.1f}, "
              f"RMSE {rows[kind]['rmse']:.4f}", flush=True)
    rows["lowrank_over_dense"] = rows["lowrank"]["median_s"] / rows["dense"]["median_s"]
    print(f"ratio: low-rank / dense median trial time = {rows['lowrank_over_dense']:.2f}", flush=True)
    return rows


def variance(facets: int, rank: int = 704, rounds: int = 5) -> dict:
    """Row norms of Φ R (F, K) with R lower triangular: ``Φ @ R`` (general) vs the map's ``row_norms`` (trmm),
    on one BLAS thread, equal results checked."""
    from ipp.bench import interleaved_times, one_blas_thread
    from ipp.map.square_root import ROW_BLOCK, row_norms

    rng = np.random.default_rng(0)
    basis, root = rng.standard_normal((facets, rank)), np.tril(rng.standard_normal((rank, rank)))

    def general():
        return np.concatenate([np.einsum("ij,ij->i", b, b) for b in
                               (basis[s:s + ROW_BLOCK] @ root for s in range(0, facets, ROW_BLOCK))])

    with one_blas_thread():
        difference = float(np.max(np.abs(general() - row_norms(basis, root)) / general()))
        times = interleaved_times({"general": general, "triangular": lambda: row_norms(basis, root)}, rounds)
    row = {name: float(np.median(t)) for name, t in times.items()} | {"max_relative_difference": difference}
    row["general_over_triangular"] = float(np.median(times["general"] / times["triangular"]))
    print(f"variance: F = {facets}, K = {rank}: general {row['general']:.2f} s, triangular {row['triangular']:.2f} s "
          f"(median of {rounds}), ratio {row['general_over_triangular']:.2f}, max relative difference "
          f"{difference:.1e}", flush=True)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipp.bench.lowrank", description=__doc__.splitlines()[0])
    parser.add_argument("cases", nargs="*", choices=(*CASES, []), default=[], help="default: all")
    parser.add_argument("--out", type=Path, default=Path("results/bench"))
    parser.add_argument("--repeats", type=int, default=3, help="ratio: trials per map (median)")
    parser.add_argument("--facets", type=int, default=100_000, help="large: airliner facets")
    parser.add_argument("--budget", type=float, default=120.0, help="flight budget (s) of a trial")
    parser.add_argument("--trials", type=int, default=10, help="proxy: trials per planning")
    parser.add_argument("--proxy-facets", type=int, default=8000, help="proxy: tank facets")
    parser.add_argument("--child", choices=CASES, help=argparse.SUPPRESS)
    parser.add_argument("--planning", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--trial", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--map", default="lowrank", help=argparse.SUPPRESS)
    parser.add_argument("--cache", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        from ipp.bench import one_blas_thread

        with one_blas_thread():
            print(json.dumps(child(args.child, args.map, args.facets, args.budget, args.cache, args.planning,
                                   args.trial), default=float))
        return 0
    results = {}
    path = args.out / "lowrank.json"
    for case in args.cases or CASES:
        if case == "ratio":
            results["ratio"] = ratio(args.repeats, args.budget)
        elif case == "proxy":
            results["proxy"] = proxy(args.trials, args.proxy_facets, args.budget)
        elif case == "variance":
            results["variance"] = variance(args.facets)
        else:
            facets = args.facets if case == "large" else 16_000
            row = _run_child(case, "lowrank", facets, args.budget)
            results[case] = row
            print(f"{case}: " + ", ".join(f"{key} {value:.1f}" if isinstance(value, float) else f"{key} {value}"
                                          for key, value in row.items() if key != "info")
                  + f"; basis {row['info']}", flush=True)
        args.out.mkdir(parents=True, exist_ok=True)
        from ipp.bench import write_json

        write_json(path, results | {"cpu_count": os.cpu_count()})
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
