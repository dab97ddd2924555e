"""One tiny real sweep shared by the issue-15 tests (viewer, report, browser, progress): 2 trials (ipp, random) on
the smoke tank (≈400 facets), 10 s budget, on 2 worker processes, with a coarse best-yaw table so that its cold
one-off precomputations stay a few seconds; then one failed trial's record is added to it (as a trial that raised
writes it) and its report is built with ``python -m analysis.report``. Built once per test run, also across
pytest-xdist workers (a lock file in the run's shared temporary folder). Its cache folder is its own and empty, so
its one-offs are cold whatever other tests computed before (tests/test_cli.py's sweeps share its settings)."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FAILED = "smoke-cylinder-heat-mgp-random-seed0-trial005-0123456789"
FAILURE = {"status": "failed", "error": "ValueError: budget=-1 (test)", "traceback": "Traceback (test)\n"}
OVERRIDES = ("experiment=smoke", "trials=1", "budget=10", "planner=ipp,random", "n_jobs=2",
             "library.yaw_spacing=3.0", "library.n_yaws=12")


def tiny_sweep(tmp_path_factory) -> Path:
    """The shared sweep's folder: ``results/`` (RESULTS_DIR), ``stdout.txt``, ``stderr.txt`` (the sweep's), ``report/``
    (its report)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = tmp_path_factory.getbasetemp()
    root = (base.parent / f"issue15-{run}") if run else base / "issue15"
    root.mkdir(parents=True, exist_ok=True)
    with open(root / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / "done").exists():
            done = subprocess.run([sys.executable, "-m", "ipp.sweep", f"results_dir={root / 'results'}",
                                   f"cache_dir={root / 'cache'}", *OVERRIDES],
                                  cwd=root, env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                                  text=True, timeout=600)
            (root / "stdout.txt").write_text(done.stdout)
            (root / "stderr.txt").write_text(done.stderr)
            if done.returncode != 0:
                raise AssertionError(f"tiny sweep failed ({done.returncode}):\n{done.stdout[-2000:]}\n"
                                     f"{done.stderr[-3000:]}")
            from ipp.records import write_failure

            write_failure(root / "results" / "_failed" / f"{FAILED}.json", FAILURE)
            built = subprocess.run([sys.executable, "-m", "analysis.report", str(root / "results"), "--out",
                                    str(root / "report")], cwd=ROOT, capture_output=True, text=True, timeout=300)
            if built.returncode != 0:
                raise AssertionError(f"report failed ({built.returncode}):\n{built.stderr[-3000:]}")
            (root / "done").write_text("")
    return root
