"""``python -m ipp.bench``: the quick benchmarks, ``--full`` adds the scale curve; writes ``DIR/bench.json``
(``--offline``: only the global planner's whole-mission plan, ``DIR/offline.json``)."""

from __future__ import annotations

import argparse
import contextlib
import datetime
import io
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from ipp.bench import one_blas_thread
from ipp.bench import write_json as write_file
from ipp.bench.heat_errors import heat_errors, report_heat_errors
from ipp.bench.offline import offline, report_offline
from ipp.bench.quick import foundation, planning, report, sensing
from ipp.bench.scale import scale
from ipp.bench.scale_report import report_scale
from ipp.bench.stages import SCALE_STAGES, SCENES, stage_main
from ipp.provenance import code_version, machine_load, provenance

RUN_KEY = "run"
"""The key of how a benchmark file was made (:func:`run_record`), what ``ipp docs-results`` pages show."""
PRINTED_KEY = "printed"
"""The key of the tables the run printed, by section (quick, scale, offline, geodesics): what its page shows."""


def shown(report, *args) -> str:
    """Print a report's tables and return the text, so the file records exactly what the run printed."""
    with contextlib.redirect_stdout(io.StringIO()) as out:
        report(*args)
    sys.stdout.write(out.getvalue())
    sys.stdout.flush()
    return out.getvalue().rstrip("\n")


def run_record(argv: list[str], started: float, started_utc: str, load_start: list[float] | None) -> dict:
    """How the run was made: :func:`ipp.provenance.provenance` (commit, code version, packages, numeric
    environment, machine), its command, start (UTC), wall time so far and the machine's load averages at its
    start and now (the timings are only as quiet as the machine was)."""
    with one_blas_thread():  # the numeric environment the benchmarks run in (its stage children: one thread too)
        made = provenance(code_version())
    return {**made, "command": shlex.join(["python", "-m", "ipp.bench", *argv]),
            "started_utc": started_utc, "wall_s": round(time.perf_counter() - started, 1),
            "load": {"start": load_start, "end": machine_load()}}


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m ipp.bench", description=__doc__.splitlines()[0].split(": ", 1)[1])
    parser.add_argument("--out", type=Path, default=Path("results/bench"), help="folder for bench.json")
    parser.add_argument("--facets", type=int, default=2190, help="tank facet count")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per timed step (median)")
    parser.add_argument("--full", action="store_true",
                        help="also the scale curve over --scenes × --sizes × --maps (hours)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 4000, 8000, 16000, 32000, 100000],
                        help="--full: facet counts (each scene's facets= argument)")
    parser.add_argument("--scenes", nargs="+", choices=SCENES, default=["tank", "airliner"],
                        help="--full: scenes of the scale curve")
    parser.add_argument("--maps", nargs="+", choices=("dense", "lowrank"), default=["dense", "lowrank"],
                        help="--full: map backends (dense only up to --dense-limit facets)")
    parser.add_argument("--dense-limit", type=int, default=16000,
                        help="--full: largest mesh with dense rows (F×F mGP; ~15 min and 12 GB at 16k)")
    parser.add_argument("--planning", choices=("full", "proxy"), default="full",
                        help="--full: map.planning of the low-rank rows (proxy: the patch proxy, ipp.map.proxy)")
    parser.add_argument("--lowrank-priors", nargs="+", default=["lbmatern"], choices=("lbmatern", "mgp"),
                        help="--full: priors of the low-rank rows")
    parser.add_argument("--trial-budget", type=float, default=120.0, help="--full: flight budget (s) of a trial")
    parser.add_argument("--exact-limit", type=int, default=2500,
                        help="--full: exact geodesics in full up to this size, above it sampled + a stand-in")
    parser.add_argument("--memory-gb", type=float, default=24.0, help="--full: memory of the projection (GB)")
    parser.add_argument("--scale-only", action="store_true", help="--full without the quick benchmarks")
    parser.add_argument("--geodesics", action="store_true",
                        help="only the heat method's error against exact MMP and the cylinder's closed form (~2 min)")
    parser.add_argument("--offline", action="store_true",
                        help="only the global planner's whole-mission plan on the tank (--facets, --seeds)")
    parser.add_argument("--seeds", type=int, default=3, help="--offline: plans timed, one per planner seed (median)")
    parser.add_argument("--stage", choices=SCALE_STAGES, help=argparse.SUPPRESS)  # internal: one stage child
    parser.add_argument("--cache", help=argparse.SUPPRESS)
    parser.add_argument("--scene", default="tank", help=argparse.SUPPRESS)  # internal: the stage child's row
    parser.add_argument("--map", default="dense", help=argparse.SUPPRESS)
    parser.add_argument("--prior", default="mgp", help=argparse.SUPPRESS)
    parser.add_argument("--result", type=Path, help=argparse.SUPPRESS)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if args.stage:
        return stage_main(args)
    path = args.out / "bench.json"
    began = time.perf_counter(), datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"), machine_load()

    def write_json(where: Path, data: dict, printed: dict[str, str]) -> None:  # how it was made, what it printed
        write_file(where, {**data, RUN_KEY: run_record(argv, *began), PRINTED_KEY: printed})

    if args.geodesics:
        with one_blas_thread():
            errors = heat_errors()
        write_json(args.out / "geodesics.json", errors, {"geodesics": shown(report_heat_errors, errors)})
        print(f"wrote {args.out / 'geodesics.json'}")
        return 0
    if args.offline:
        with one_blas_thread():
            timed = offline(args.facets, seeds=args.seeds)
        write_json(args.out / "offline.json", timed, {"offline": shown(report_offline, timed)})
        print(f"wrote {args.out / 'offline.json'}")
        return 0
    results, printed = {}, {}
    if not (args.full and args.scale_only):
        with one_blas_thread():
            results = _run(args)
        printed["quick"] = shown(report, results)
        write_json(path, results, printed)
    if args.full:
        results["scale"] = scale(args, on_row=lambda partial: write_json(path, {**results, "scale": partial}, printed))
        printed["scale"] = shown(report_scale, results["scale"])
        write_json(path, results, printed)
    print(f"wrote {path}")
    return 0


def _run(args) -> dict:
    return {
        "machine": {"python": platform.python_version(), "processor": platform.machine(),
                    "numpy": np.__version__},
        "foundation": foundation(args.facets, args.repeats),
        "sensing": sensing(args.repeats),
        "objective": planning(args.facets, args.repeats),
    }


if __name__ == "__main__":
    sys.exit(main())
