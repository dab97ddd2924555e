"""Golden digest: a cold-cache sweep whose final numbers must not move between machines (issue 24, item 1).

The digest (``tests/golden/tank.json``) holds the final Tr(P) and RMSE of each planner and trial of a small sweep
on the full tank (:data:`OVERRIDES`: ipp, coverage and random, one trial each, 120 s), with the overrides, the
code version and the numeric environment (numpy's SIMD dispatch, BLAS) that made it. tests/test_golden.py
recomputes it twice in subprocesses with an EMPTY cache dir, under this CPU's own dispatch and under the baseline
dispatch (:func:`baseline_env`), checks that the two really dispatched differently, and compares both with the
digest to :data:`RTOL` relative.

Regenerate (a commit that changes the digest must say why)::

    python -m ipp.golden --write tests/golden/tank.json

Check by hand (prints every value that moved; exit 1 if one did)::

    python -m ipp.golden --check tests/golden/tank.json [--baseline]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

OVERRIDES = ("planner=ipp,coverage,random", "trials=1", "budget=120", "seed=0", "experiment_name=golden",
             "n_jobs=1")
"""The sweep of the digest: the three planners on the default scene (the full 2224-facet tank), one trial each."""
RTOL = 1e-6
"""Relative tolerance of the comparison with the digest: far above round-off that leaves decisions alone
(~1e-12 after a mission), far below what one different decision changes (≥ 1e-3 relative in Tr(P))."""
AMPLIFIED = {"ipp": 0.05}
"""Planners whose CMA-ES amplifies the last-bit differences of another numpy dispatch into another trajectory (issue
24 item 1: equal only statistically there), with the relative tolerance of their values under the baseline
dispatch; under the CPU's own dispatch they keep :data:`RTOL`. Measured on the 2-CPU AMD EPYC (OpenBLAS Haswell
kernel; the digest's machine had SkylakeX, where the baseline run matched), commit c15e32f: ipp trial 0 flew the
same poses to 1e-9 through 7 replans (115 s), then replan 8's CMA-ES ended 7 mm away; final Tr(P) 77.91 vs 77.41
(0.65 %), RMSE 0.1117 vs 0.1103 (1.3 %). Coverage and random decide identically (5.8e-14)."""
BASELINE_OFF = ("X86_V4", "AVX512_ICL", "X86_V3")
"""numpy dispatch targets switched off for the baseline run (``NPY_DISABLE_CPU_FEATURES``), those this CPU has."""
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""One BLAS thread, as in a sweep's workers (ipp.conf's joblib launcher)."""
_PROBE = (  # numpy omits "found" when every dispatch target is switched off
    "import json, numpy; s = numpy.show_config(mode='dicts')['SIMD Extensions']; "
    "print(json.dumps({'baseline': list(s['baseline']), 'found': list(s.get('found', []))}))")


def dispatch(env: dict[str, str]) -> dict[str, list[str]]:
    """What numpy dispatches in a fresh process with environment ``env``: {"baseline": [...], "found": [...]}."""
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def own_env() -> dict[str, str]:
    """This process's environment without ``NPY_DISABLE_CPU_FEATURES`` (the CPU's own dispatch), one BLAS thread."""
    env = {key: value for key, value in os.environ.items() if key != "NPY_DISABLE_CPU_FEATURES"}
    return {**env, **ONE_THREAD}


def baseline_env() -> dict[str, str]:
    """:func:`own_env` with ``NPY_DISABLE_CPU_FEATURES`` naming the :data:`BASELINE_OFF` targets this CPU
    dispatches (numpy refuses to disable one it does not have). Raises if it has none of them: then there is no
    second dispatch to compare with."""
    env = own_env()
    found = dispatch(env)["found"]
    off = [feature for feature in BASELINE_OFF if feature in found]
    if not off:
        raise RuntimeError(f"golden: this CPU dispatches none of {', '.join(BASELINE_OFF)} (numpy found {found}), "
                           "expected at least one to switch off for the baseline run")
    return {**env, "NPY_DISABLE_CPU_FEATURES": " ".join(off)}


def compute(env: dict[str, str], keep: Path | None = None) -> dict:
    """Run the :data:`OVERRIDES` sweep in a subprocess with ``env`` and an empty cache and results dir (in a
    temporary folder, removed; the results are kept in the new folder ``keep`` if given), and return its digest:
    {"overrides", "code_version", "numeric_env_id", "dispatch", "seconds", "values": {planner: {trial: {"trace",
    "rmse", "t"}}}}."""
    import pandas as pd

    from ipp import records

    with tempfile.TemporaryDirectory() as folder:
        results, cache = Path(keep) if keep else Path(folder, "results"), Path(folder, "cache")
        if results.exists():
            raise FileExistsError(f"golden: keep={results} exists, expected a new folder (the sweep would resume)")
        cache.mkdir()
        started = time.perf_counter()
        run = subprocess.run([sys.executable, "-m", "ipp.sweep", *OVERRIDES, f"results_dir={results}",
                              f"cache_dir={cache}"], env=env, capture_output=True, text=True)
        seconds = time.perf_counter() - started
        if run.returncode != 0:
            raise RuntimeError(f"golden: the sweep failed (exit {run.returncode}): {run.stderr.strip()[-2000:]}")
        values, metas = {}, []
        for path in sorted(results.glob("*.parquet")):
            meta = records.read_metadata(path)
            table = pd.read_parquet(path)
            last = table.loc[table["t"].idxmax()]
            planner, trial = str(table["planner"].iloc[0]), str(int(table["trial"].iloc[0]))
            values.setdefault(planner, {})[trial] = {"trace": float(last["trace"]), "rmse": float(last["rmse"]),
                                                     "t": float(last["t"])}
            metas.append(meta)
    if not metas:
        raise RuntimeError(f"golden: the sweep wrote no trial file into {results}")
    versions = sorted({meta.get("code_version", "?") for meta in metas})
    envs = sorted({meta.get("numeric_env_id", "") for meta in metas})
    return {"overrides": list(OVERRIDES), "code_version": ",".join(versions), "numeric_env_id": ",".join(envs),
            "dispatch": dispatch(env), "seconds": round(seconds, 1), "values": values}


def differences(digest: dict, expected: dict, rtol: float = RTOL, per_planner: dict | None = None) -> list[str]:
    """One line per value of ``expected["values"]`` that ``digest`` lacks or differs from beyond ``rtol``
    relative (``per_planner[planner]`` where given, e.g. :data:`AMPLIFIED`; and per planner or trial that only
    ``digest`` has): "planner trial key: value, expected e"."""
    lines = []
    got, want = digest["values"], expected["values"]
    for planner in sorted(set(got) | set(want)):
        for trial in sorted(set(got.get(planner, {})) | set(want.get(planner, {})), key=int):
            a, b = got.get(planner, {}).get(trial), want.get(planner, {}).get(trial)
            if a is None or b is None:
                lines.append(f"{planner} trial {trial}: {'missing' if a is None else 'not in the digest'}")
                continue
            tolerance = (per_planner or {}).get(planner, rtol)
            for key in ("trace", "rmse"):
                if not math.isclose(a[key], b[key], rel_tol=tolerance, abs_tol=0.0):
                    lines.append(f"{planner} trial {trial} {key}: {a[key]!r}, expected {b[key]!r} "
                                 f"(relative difference {abs(a[key] - b[key]) / abs(b[key]):.3g} > {tolerance:g})")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ipp.golden", description=__doc__.split("\n\n")[0])
    action = parser.add_mutually_exclusive_group(required=True)
    action.add_argument("--write", type=Path, metavar="JSON", help="recompute the digest and write it here")
    action.add_argument("--check", type=Path, metavar="JSON", help="recompute and compare with this digest")
    parser.add_argument("--baseline", action="store_true", help="under the baseline dispatch (BASELINE_OFF off)")
    parser.add_argument("--keep", type=Path, metavar="DIR", help="keep the sweep's results in this new folder")
    args = parser.parse_args(argv)
    digest = compute(baseline_env() if args.baseline else own_env(), args.keep)
    if args.write:
        args.write.parent.mkdir(parents=True, exist_ok=True)
        args.write.write_text(json.dumps(digest, indent=1, sort_keys=True) + "\n")
        print(f"golden: wrote {args.write} ({digest['seconds']:.0f} s, {digest['numeric_env_id']})")
        return 0
    lines = differences(digest, json.loads(args.check.read_text()), per_planner=AMPLIFIED if args.baseline else None)
    for line in lines:
        print(f"golden: {line}")
    print(f"golden: {'MOVED' if lines else 'unchanged'} ({digest['seconds']:.0f} s, {digest['numeric_env_id']})")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
