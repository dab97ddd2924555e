"""Reliability (issue 7): sweeps killed with SIGKILL and resumed, determinism, the bad-input catalogue,
damaged cache and trial files, numerical guards of the planner.

Every sweep here is a real ``python -m ipp.sweep`` process (3 planners × 2 trials on a 300-facet tank,
10 s budget). Exact kill points come from the test hook ``IPP_TEST_KILL=<point>:<glob>`` (ipp.cache):
the process SIGKILLs itself right after a temporary file is written and synced, before it is published
(``records``, ``cache``), or after a mission is flown, before anything is written (``trial``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import trimesh

from ipp import cache
from ipp.records import COLUMNS, is_complete, read_metadata

ROOT = Path(__file__).resolve().parents[1]
SWEEP = ("planner=ipp,coverage,random", "trials=2", "budget=10", "scene.facets=300", "seed=7")
EXPECTED = {(planner, trial) for planner in ("ipp", "coverage", "random") for trial in (0, 1)}
WALL_TIME = ("plan_s",)  # the one column that may differ between identical runs
FIGURES: dict[str, dict] = {}  # kill/resume figures, printed at the end of the module (pytest -s)


def environment(**extra) -> dict:
    env = {key: value for key, value in os.environ.items() if key not in ("IPP_TEST_KILL", "HYDRA_FULL_ERROR")}
    return {**env, "PYTHONPATH": str(ROOT), **extra}


def command(results, *overrides) -> list[str]:
    return [sys.executable, "-m", "ipp.sweep", f"results_dir={results}", *overrides]


def run(results, *overrides, cwd=ROOT, **extra) -> subprocess.CompletedProcess:
    return subprocess.run(command(results, *overrides), cwd=cwd, env=environment(**extra), capture_output=True,
                          text=True, timeout=600)


def succeeded(done: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert done.returncode == 0, f"exit {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


def metrics(table: pd.DataFrame) -> pd.DataFrame:
    """The records without wall times, in a canonical order."""
    return table.drop(columns=list(WALL_TIME)).sort_values(["planner", "trial", "t"]).reset_index(drop=True)


def assert_bitwise_equal(a: pd.DataFrame, b: pd.DataFrame) -> None:
    a, b = metrics(a), metrics(b)
    assert list(a.columns) == list(b.columns) and len(a) == len(b)
    for column in a.columns:
        x, y = a[column].to_numpy(), b[column].to_numpy()
        if x.dtype.kind == "f":
            assert x.dtype == y.dtype and np.array_equal(x.view(np.uint64), y.view(np.uint64)), column
        else:
            assert np.array_equal(x, y), column


def audit(results: Path) -> dict:
    """What a reader finds in ``results``: which trials, how many times each, and anything partial."""
    files = sorted(results.glob("*.parquet"))
    seen: Counter = Counter()
    rows = 0
    for path in files:
        assert is_complete(path), path
        table = pd.read_parquet(path)
        (key,) = set(zip(table.planner, table.trial.astype(int), strict=True))
        seen[key] += 1
        rows += len(table)
    table = pd.read_parquet(results) if files else pd.DataFrame(columns=list(COLUMNS))
    assert len(table) == rows  # the dataset reads the trial files and nothing else (no temporaries)
    return {"files": len(files), "found": set(seen), "duplicated": sum(n - 1 for n in seen.values()),
            "temporaries": sorted(p.name for p in results.rglob("*.tmp")), "table": table,
            "failed": sorted(p.name for p in (results / "_failed").glob("*"))}


def assert_cache_sound(folder: Path) -> None:
    """Every cache entry reads back with valid CRCs; no temporary is left."""
    entries = sorted(folder.rglob("*.npz"))
    assert entries
    for entry in entries:
        with zipfile.ZipFile(entry) as archive:
            assert archive.testzip() is None, entry
    assert not list(folder.rglob("*.tmp"))


@pytest.fixture(scope="module")
def warm_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def baseline(tmp_path_factory, warm_cache):
    """The uninterrupted sweep (one process, cold cache): what every other run must reproduce bit for bit."""
    results, cwd = tmp_path_factory.mktemp("baseline") / "results", tmp_path_factory.mktemp("cwd-a")
    succeeded(run(results, *SWEEP, "n_jobs=1", f"cache_dir={warm_cache}", cwd=cwd))
    found = audit(results)
    assert found["found"] == EXPECTED and found["duplicated"] == 0 and not found["temporaries"]
    return results, found["table"]


# -- 1. kill and resume ----------------------------------------------------------------------------------

ORDER = [(planner, trial) for trial in (0, 1) for planner in ("ipp", "coverage", "random")]  # jobs, n_jobs=1


def _pattern(job, suffix="-*") -> str:
    planner, trial = job
    return f"*-{planner}-seed7-trial{trial:03d}{suffix}"


def _kill_externally(args, cwd, results) -> int:
    """Start the sweep, SIGKILL its whole process group as soon as a new trial file appears (another trial
    is in flight then), and wait until every process of the group is gone."""
    before = set(results.glob("*.parquet"))
    process = subprocess.Popen(args, cwd=cwd, env=environment(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    while set(results.glob("*.parquet")) <= before and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert process.poll() is None, "the sweep finished before it could be killed"
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=60)
    for _ in range(500):
        try:
            os.killpg(process.pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.02)
    return process.returncode


@pytest.mark.slow  # a minute of sweeps; resuming a rerun stays in CI (test_sweep.py::test_rerun_resumes_...)
def test_a_sweep_killed_at_six_points_resumes_with_every_trial_exactly_once(baseline, tmp_path):
    """The same sweep (cold private cache) is SIGKILLed again and again, each time at a different point,
    each run resuming the last; after every kill the folder holds only complete trials, and the final run
    completes the sweep with every trial exactly once, bit for bit as the uninterrupted baseline."""
    results, cwd, cache_folder = tmp_path / "results", tmp_path / "cwd", tmp_path / "cache"
    cwd.mkdir()

    def overrides(n_jobs=1):
        return (*SWEEP, f"n_jobs={n_jobs}", f"cache_dir={cache_folder}")

    def remaining():
        return [job for job in ORDER if job not in audit(results)["found"]]

    # (name, how) in order; hooks aim at the jobs still to run, in the order the sweep runs them: most at
    # the second, so that each run also completes a trial (the one before) and the next one resumes more
    steps = [
        ("during a cache write (the mGP prior, cold cache)", lambda: ("cache:prior/*", 1)),
        ("externally, the whole process group, mid-trial, 2 workers", lambda: (None, 2)),
        ("during a trial's Parquet write", lambda: (f"records:{_pattern(remaining()[1], '-??????????.parquet')}", 1)),
        ("during a per-trial aux write", lambda: (f"records:{_pattern(remaining()[1], '-*.maps.parquet')}", 1)),
        ("after a mission, before any write", lambda: (f"trial:{_pattern(remaining()[0])}", 1)),
        ("a worker killed (as by the OOM killer), 2 workers", lambda: (f"trial:{_pattern(remaining()[1])}", 2)),
    ]
    left_over = 0
    for name, how in steps:
        hook, n_jobs = how()
        complete = audit(results)["found"]
        if hook is None:
            code = _kill_externally(command(results, *overrides(n_jobs)), cwd, results)
            assert code == -signal.SIGKILL
            stdout = ""
        else:
            killed = run(results, *overrides(n_jobs), cwd=cwd, IPP_TEST_KILL=hook)
            # the main process killed itself (-9), or lost a worker and says so (1); never success
            assert killed.returncode == (-signal.SIGKILL if n_jobs == 1 else 1), (name, killed.stderr[-3000:])
            stdout = killed.stdout
            if left_over:  # the previous kill's temporaries are gone before any job runs
                assert f"removed {left_over} temporary files left by an interrupted run" in stdout, name
        after = audit(results)  # readable after the kill: only complete trials, nothing partial, no duplicate
        assert complete <= after["found"] < EXPECTED and after["duplicated"] == 0, name
        assert all(temporary.startswith(".") for temporary in after["temporaries"])  # hidden from readers
        left_over = len(list(results.glob(".*.tmp")) + list((results / "_aux").glob(".*.tmp")))
        if hook and hook.startswith("records"):
            assert left_over == 1, (name, after["temporaries"])  # the kill point was reached
        if hook and hook.startswith("cache"):
            assert list(cache_folder.rglob("*.tmp")), name
        FIGURES[name] = {"exit": "SIGKILL" if n_jobs == 1 or hook is None else "1 (worker lost)",
                         "complete before": len(complete), "complete after": len(after["found"]),
                         "expected": len(EXPECTED), "duplicated": after["duplicated"],
                         "temporaries left": len(after["temporaries"])}

    complete = audit(results)["found"]
    resumed = succeeded(run(results, *overrides(), cwd=cwd))
    assert f"{len(complete)} already complete" in resumed.stdout
    final = audit(results)
    FIGURES["final rerun"] = {"expected": len(EXPECTED), "found": len(final["found"]),
                              "duplicated": final["duplicated"], "files": final["files"]}
    assert final["found"] == EXPECTED and final["files"] == len(EXPECTED) and final["duplicated"] == 0
    assert not final["temporaries"] and not final["failed"]
    assert_bitwise_equal(final["table"], baseline[1])  # resuming changed nothing
    assert_cache_sound(cache_folder)
    assert not list(cwd.iterdir())
    assert "0 failed" in resumed.stdout


@pytest.mark.slow  # CI time; python -m pytest -m slow runs it
def test_damaged_cache_entries_and_trial_files_are_rebuilt_not_trusted(baseline, warm_cache, tmp_path):
    damaged_cache = tmp_path / "cache"
    shutil.copytree(warm_cache, damaged_cache)
    (prior,) = (damaged_cache / "prior").glob("*.npz")
    (geodesic,) = (damaged_cache / "geodesic").glob("*.npz")
    (esdf,) = (damaged_cache / "esdf").glob("*.npz")
    data = bytearray(prior.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 8] = bytes(255 - b for b in data[middle:middle + 8])  # flipped bits, same size
    prior.write_bytes(bytes(data))
    geodesic.write_bytes(geodesic.read_bytes()[: geodesic.stat().st_size // 2])  # truncated
    esdf.write_bytes(b"not a cache entry at all")  # garbage
    results = tmp_path / "results"
    sweep = (*(o for o in SWEEP if not o.startswith("planner=")), "planner=random", "n_jobs=1",
             f"cache_dir={damaged_cache}")  # 2 of the baseline's trials (same settings, same config hash)
    expected = baseline[1][baseline[1].planner == "random"]
    done = succeeded(run(results, *sweep))
    log = done.stdout + done.stderr
    for entry in (prior, geodesic, esdf):
        assert f"cache entry {entry} is damaged" in log
    assert_cache_sound(damaged_cache)
    assert_bitwise_equal(audit(results)["table"], expected)

    # A damaged trial file counts as missing: that trial runs again, the others are kept.
    victim = sorted(results.glob("*-random-seed7-trial001-*.parquet"))[0]
    chunk = pq.ParquetFile(victim).metadata.row_group(0).column(COLUMNS.index("trace"))
    data = bytearray(victim.read_bytes())
    assert chunk.dictionary_page_offset is not None  # the trace values sit in the dictionary page, just before
    data[chunk.data_page_offset - 1] ^= 0xFF  # the data page (of dictionary indices): damage a value
    victim.write_bytes(bytes(data))
    assert not is_complete(victim)
    done = succeeded(run(results, *sweep))
    assert "2 trials: 1 ran, 1 already complete, 0 failed" in done.stdout
    after = audit(results)
    assert after["found"] == {("random", 0), ("random", 1)} and after["duplicated"] == 0
    assert_bitwise_equal(after["table"], expected)


def test_cache_rejects_damaged_entries_and_removes_orphaned_temporaries(tmp_path):
    calls = []

    def compute():
        calls.append(1)
        return {"a": np.arange(5000.0), "b": np.eye(3)}

    first = cache.cached("kind", "key", compute, tmp_path, keys=("a", "b"))
    entry = tmp_path / "kind" / "key.npz"
    good = entry.read_bytes()
    middle = len(good) // 2
    damages = {"flipped": good[:middle] + bytes([good[middle] ^ 1]) + good[middle + 1:],
               "truncated": good[: len(good) - 100], "garbage": b"\x00" * 64, "empty": b""}
    for label, damaged in damages.items():
        entry.write_bytes(damaged)
        again = cache.cached("kind", "key", compute, tmp_path, keys=("a", "b"))
        assert np.array_equal(again["a"], first["a"]), label
        assert entry.read_bytes() == good, label  # rebuilt and replaced
    assert len(calls) == 1 + len(damages)
    cache.cached("kind", "key", compute, tmp_path, keys=("a", "b", "c"))  # an entry lacking a key
    assert len(calls) == 2 + len(damages)
    orphan = tmp_path / "kind" / "key.npzdeadbeef.tmp"  # a writer killed before its os.replace
    orphan.write_bytes(b"half")
    entry.unlink()
    cache.cached("kind", "key", compute, tmp_path)
    assert not orphan.exists() and entry.exists()


def test_no_damaged_trial_file_counts_as_complete(baseline, tmp_path):
    """Flip one byte anywhere in a trial file: either the file is no longer complete (and its trial reruns)
    or it still reads back exactly the same (the byte was in statistics or padding)."""
    source = sorted(baseline[0].glob("*.parquet"))[0]
    good, table, meta = source.read_bytes(), pd.read_parquet(source), read_metadata(source)
    path = tmp_path / source.name
    outcomes = Counter()
    for position in range(0, len(good), 37):
        damaged = bytearray(good)
        damaged[position] ^= 0x01
        path.write_bytes(bytes(damaged))
        if not is_complete(path):
            outcomes["rejected"] += 1
        else:
            assert pd.read_parquet(path).equals(table) and read_metadata(path) == meta, position
            outcomes["unchanged"] += 1
    assert outcomes["rejected"] > len(good) // 37 // 3


def test_trial_files_written_before_digests_still_count_as_complete(tmp_path):
    """Results from before this check (no digest, no page checksums) are not rerun: they count if they read
    back whole with status ok."""
    import pyarrow as pa

    arrow = pa.Table.from_pandas(pd.DataFrame({"t": [0.0, 5.0]}), preserve_index=False)
    arrow = arrow.replace_schema_metadata({**arrow.schema.metadata, b"ipp": json.dumps({"status": "ok"}).encode()})
    pq.write_table(arrow, tmp_path / "old.parquet")
    assert is_complete(tmp_path / "old.parquet")
    (tmp_path / "cut.parquet").write_bytes((tmp_path / "old.parquet").read_bytes()[:-20])
    assert not is_complete(tmp_path / "cut.parquet")


# -- 2. determinism ----------------------------------------------------------------------------------------

def test_same_config_and_seed_give_bitwise_identical_metrics(baseline, warm_cache, tmp_path):
    """Baseline: one process, cold cache, planner order ipp,coverage,random, cwd A. Here: 2 workers, warm
    cache, reversed order, another cwd and a relative results_dir."""
    cwd = tmp_path / "cwd-b"
    cwd.mkdir()
    overrides = [o if not o.startswith("planner=") else "planner=random,coverage,ipp" for o in SWEEP]
    done = succeeded(run("results", *overrides, "n_jobs=2", f"cache_dir={warm_cache}", cwd=cwd))
    assert "sweep of 6 trials on 2 workers" in done.stdout
    found = audit(cwd / "results")
    assert found["found"] == EXPECTED
    assert_bitwise_equal(found["table"], baseline[1])
    stems = sorted(p.name for p in (cwd / "results").glob("*.parquet"))
    assert stems == sorted(p.name for p in baseline[0].glob("*.parquet"))  # same config hashes


# -- 4. numerical guards, recorded per trial ------------------------------------------------------------------

def test_every_trial_records_a_healthy_final_covariance(baseline):
    results, _ = baseline
    for path in results.glob("*.parquet"):
        meta = read_metadata(path)
        assert meta["covariance_ok"] is True
        assert meta["final_symmetry_error"] <= 1e-9 * meta["final_trace"]
        assert meta["final_min_eigenvalue"] is None  # only a failing map pays for its eigenvalues
        assert isinstance(meta["planner_notes"], list)


@pytest.mark.parametrize(("damage", "ok"), [("none", True), ("tiny negative eigenvalue", True),
                                            ("negative eigenvalue", False), ("asymmetric", False), ("NaN", False)])
def test_covariance_health_flags_what_is_not_symmetric_psd(damage, ok):
    """The Cholesky PSD check against eigenvalues constructed on purpose, at either side of the tolerance."""
    from ipp.map import PSD_TOLERANCE
    from ipp.map import covariance_health as _covariance_health

    rng = np.random.default_rng(0)
    basis, _ = np.linalg.qr(rng.standard_normal((50, 50)))
    eigenvalues = rng.uniform(0.1, 2.0, 50)
    bound = PSD_TOLERANCE * eigenvalues[1:].sum()
    eigenvalues[0] = {"none": 0.0, "tiny negative eigenvalue": -0.5 * bound}.get(damage, -10 * bound)
    cov = (basis * eigenvalues) @ basis.T
    cov = 0.5 * (cov + cov.T)
    if damage == "asymmetric":
        cov[0, 1] += 1e-3
        cov[0, 0] += 10 * bound  # PSD, but not symmetric
    if damage == "NaN":
        cov[3, 3] = np.nan
    health = _covariance_health(cov)
    assert health["covariance_ok"] is ok
    if damage == "negative eigenvalue":
        assert health["final_min_eigenvalue"] == pytest.approx(eigenvalues[0], rel=1e-6)
    if ok:
        assert health["final_min_eigenvalue"] is None


@pytest.fixture(scope="module")
def tank_world(baseline, warm_cache):
    """The sweep's 300-facet tank world and mGP prior, from the cache the baseline filled."""
    from ipp.planners import World
    from ipp.priors import mgp
    from ipp.scenes import cylinder_tank

    scene = cylinder_tank(facets=300)
    return World.build(scene, cache=warm_cache), mgp(scene, cache=warm_cache)


def _break_cmaes(failure: str, monkeypatch) -> None:
    """Make CMA-ES go wrong: NaN candidates, or a failed Cholesky or NaN in every objective it evaluates
    (the greedy plan's own evaluation stays sound)."""
    import cma

    from ipp.planners import base
    from ipp.planners.informative import InformativePlanner

    if failure == "CMA-ES returns NaN candidates":
        monkeypatch.setattr(cma.CMAEvolutionStrategy, "ask",
                            lambda self, *args, **kwargs: [np.full(self.N, np.nan) for _ in range(self.popsize)])
        return
    evaluate, optimize, inside = base.Objective.evaluate_many, InformativePlanner.optimize_waypoints, []

    def broken_objective(self, trajectories):
        if not inside:
            return evaluate(self, trajectories)
        if failure == "failed Cholesky in the objective":
            raise np.linalg.LinAlgError("Matrix is not positive definite")
        return [dataclasses.replace(e, utility=float("nan")) for e in evaluate(self, trajectories)]

    def optimizing(*args, **kwargs):
        inside.append(1)
        try:
            return optimize(*args, **kwargs)
        finally:
            inside.pop()

    monkeypatch.setattr(base.Objective, "evaluate_many", broken_objective)
    monkeypatch.setattr(InformativePlanner, "optimize_waypoints", optimizing)


@pytest.mark.parametrize("failure", ["CMA-ES returns NaN candidates", "failed Cholesky in the objective",
                                     "NaN objective everywhere"])
def test_cmaes_failures_fly_the_greedy_plan_and_are_recorded(failure, tank_world, monkeypatch):
    from ipp.fields import heat
    from ipp.map import GaussianMap
    from ipp.mission import default_start, run_mission
    from ipp.planners import InformativePlanner, Objective

    world, prior = tank_world
    planner = InformativePlanner(iterations=3)
    start = default_start(world)
    gmap = GaussianMap.from_prior(prior, world.scene.mapped)
    objective = Objective(world, gmap, 0.0, 30.0, planner.collision_weight)
    greedy = world.trajectory(planner.greedy(world, objective, start))
    _break_cmaes(failure, monkeypatch)
    flown = planner.plan(world, gmap, start, 0.0, 30.0, np.random.default_rng(0))
    assert planner.report.chosen == "greedy" and planner.report.fallback.startswith("CMA-ES abandoned")
    assert np.array_equal(flown.waypoints, greedy.waypoints)
    result = run_mission(world, InformativePlanner(iterations=3), prior, heat(world.scene, 0), 12.0,
                         np.random.default_rng(1), np.random.default_rng(2))
    assert result.planner_notes and all("CMA-ES abandoned" in note for note in result.planner_notes)
    table = pd.DataFrame(result.records)
    assert np.isfinite(table[["trace", "rmse", "nll", "x", "y", "z"]].to_numpy()).all()
    assert table.trace.is_monotonic_decreasing


# -- 3. the bad-input catalogue --------------------------------------------------------------------------------

BASE = {"trials": "1", "planner": "random", "budget": "10", "n_jobs": "1"}
TANK = {"scene.facets": "300"}


def _file_scene(name):
    return lambda d: {"scene": "file", "scene.path": str(d / name)}


def _csv_field(name):
    return lambda d: {"scene": "file", "scene.path": str(d / "part.stl"), "field": "csv", "field.path": str(d / name)}


def _tank(**overrides):
    return lambda d: {**TANK, **overrides}


# id: (overrides from the inputs folder, regex the one-line message must match, results_dir kind)
CATALOGUE = {
    # mesh files
    "mesh: empty file": (_file_scene("empty.stl"), r"mesh file '.*empty\.stl' has no faces, expected a triangle mesh"),
    "mesh: binary garbage": (_file_scene("garbage.stl"), r"mesh file '.*garbage\.stl' has no faces, expected a "
                                                         "triangle mesh"),
    "mesh: text, not a mesh": (_file_scene("words.obj"), r"mesh file '.*words\.obj' has no faces, expected a "
                                                         "triangle mesh"),
    "mesh: NaN vertices": (_file_scene("nan.obj"),
                           r"mesh file '.*nan\.obj' has 1 vertices with NaN/inf coordinates, expected finite"),
    "mesh: all faces degenerate": (_file_scene("degenerate.stl"), r"mesh file '.*degenerate\.stl': 3 of 3 faces are "
                                                                  r"degenerate \(zero area\), expected a majority"),
    "mesh: over the facet limit": (_file_scene("big.stl"), r"map=dense: 20480 facets, expected at most 20000 "
                                                           r"\(the covariance is dense F×F\); use map=lowrank"),
    "mesh: scene.path not given": (lambda d: {"scene": "file"}, r"scene\.path is not set, expected a mesh file"),
    "csv: missing column": (_csv_field("no_z.csv"), r"field file '.*no_z\.csv' lacks columns \['z'\], expected "
                                                    "header x,y,z,value"),
    "csv: non-numeric cell": (_csv_field("words.csv"), r"field file '.*words\.csv' row 5: value='hot', expected a "
                                                       "number"),
    "csv: NaN cell": (_csv_field("nan.csv"), r"field file '.*nan\.csv' row 7: z is NaN/inf or blank, expected a "
                                             "finite number"),
    "csv: empty file": (_csv_field("empty.csv"), r"field file '.*empty\.csv' is empty, expected a header"),
    "csv: header only": (_csv_field("header.csv"), r"field file '.*header\.csv' has no rows, expected at least one"),
    "csv: wrong units (mm)": (_csv_field("millimetres.csv"), r"field file '.*millimetres\.csv': a facet centre is "
                                                             r"[0-9.]+ m from the nearest point, expected at most "
                                                             r"[0-9.]+ m \(wrong units\? scale=1\.0\)"),
    "csv: field.path not given": (lambda d: {**TANK, "field": "csv"}, r"field\.path is not set, expected a CSV file"),
    # configs
    "config: unknown planner": (_tank(planner="foo"), r"planner=foo, expected one of coverage, global, ipp, mcts, "
                                                      "random"),
    "config: unknown planner in a sweep": (_tank(planner="random,foo"), r"planner=foo, expected one of coverage, "
                                                                        "global, ipp, mcts, random"),
    "config: unknown prior": (_tank(prior="bar"), r"prior=bar, expected one of identity, lbmatern, (\w+, )*mgp, spd"),
    "config: unknown scene": (lambda d: {"scene": "hangar"}, r"scene=hangar, expected one of airliner, cylinder, file"),
    "config: unknown key": (_tank(colour="red"), r"colour: no such setting, expected a key of ipp/conf"),
    "config: budget zero": (_tank(budget="0"), r"budget=0\.0, expected a positive flight time in s"),
    "config: budget negative": (_tank(budget="-5.0"), r"budget=-5\.0, expected a positive flight time in s"),
    "config: budget not a number": (_tank(budget="soon"), r"budget='soon', expected a positive flight time in s"),
    "config: trials zero": (_tank(trials="0"), r"trials=0, expected a positive number of trials per combination"),
    "config: FoV 180°": (_tank(**{"sensor.fov_h_deg": "180"}), r"Camera: fov_h_deg=180\.0, expected degrees in "
                                                               r"\(0, 180\)"),
    "config: min range >= max range": (_tank(**{"sensor.min_range": "8"}), r"Camera: min_range=8\.0 >= "
                                                                           r"max_range=8\.0, expected min_range < "
                                                                           "max_range"),
    "config: negative speed": (_tank(**{"trajectory.v_max": "-1"}), r"trajectory\.v_max=-1\.0, expected a positive "
                                                                    r"speed in m/s"),
    "config: planner setting": (_tank(planner="ipp", **{"planner.iterations": "-1"}),
                                r"ipp planner: iterations=-1, expected >= 0"),
    "config: prior lengthscale": (_tank(**{"prior.lengthscale": "-1"}), r"mgp: lengthscale=-1\.0, expected a positive "
                                                                        "number"),
    # issue 12: each passed the pre-flight, then failed every trial or said nothing of the key; the rest of
    # the settings × (string, negative, 0, nan, inf) is checked in-process by tests/test_preflight.py
    "config: planner setting not a number": (_tank(planner="ipp", **{"planner.iterations": "abc"}),
                                             r"planner\.iterations='abc', expected an integer"),
    "config: zero noise": (_tank(**{"sensor.noise_a": "0"}), r"Camera: noise_a=0\.0, expected a positive finite "
                                                            "number"),
    "config: random SPD prior with dof 0": (_tank(prior="spd", **{"prior.dof": "0"}),
                                            r"spd: dof=0, expected a positive integer"),
    "config: infinite setting": (_tank(**{"trajectory.a_max": "inf"}), r"trajectory\.a_max=inf, expected a positive "
                                                                       "acceleration in m/s²"),
    "config: interval sweep": (_tank(budget="interval(5,10)"), r"budget=interval\(5,10\), expected values to sweep"),
    "config: malformed override": (_tank(budget="["), r"cannot parse the override 'budget=\[': .*expected key=value"),
    "results_dir: is a file": ("file", r"results_dir='.*a-file' is a file, expected a folder"),
    "results_dir: inside a file": ("inside-file", r"results_dir='.*a-file/results': '.*a-file' is a file, "
                                                  "expected a folder"),
    "results_dir: read-only folder": ("read-only", r"results_dir='.*read-only/results', expected a writable folder"),
    "results_dir: exists, bad budget": ("existing", r"budget=-1\.0, expected a positive flight time in s"),
}
NOT_ERRORS = {"mesh with a hole": (lambda d: {"scene": "file", "scene.path": str(d / "holed.stl"), "budget": "5"}, "")}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The malformed files (and two good ones: a part in metres and its field)."""
    d = tmp_path_factory.mktemp("inputs")
    rng = np.random.default_rng(0)
    (d / "empty.stl").write_bytes(b"")
    (d / "garbage.stl").write_bytes(rng.bytes(4096))
    (d / "garbage.ply").write_bytes(rng.bytes(4096))
    (d / "words.obj").write_text("this is not a mesh\njust words\n")
    box = trimesh.creation.box((4.0, 4.0, 4.0))
    vertices = box.vertices.copy()
    vertices[0, 0] = np.nan
    (d / "nan.obj").write_text("".join(f"v {x} {y} {z}\n" for x, y, z in vertices)
                               + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in box.faces))
    trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], [[0, 1, 2], [1, 2, 3], [0, 2, 3]],
                    process=False).export(d / "degenerate.stl")
    big = trimesh.creation.icosphere(subdivisions=5, radius=5.0)
    big.apply_translation([0, 0, 5.0])
    big.export(d / "big.stl")
    part = trimesh.creation.box((6.0, 4.0, 5.0))
    part.apply_translation([0, 0, 2.5])
    part = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=1.8))
    part.export(d / "part.stl")
    holed = part.copy()
    holed.update_faces(np.arange(len(holed.faces)) >= 4)  # four facets cut out: a hole
    holed.export(d / "holed.stl")
    nodes, _ = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=0.5)
    good = pd.DataFrame({"x": nodes[:, 0], "y": nodes[:, 1], "z": nodes[:, 2], "value": 20 + nodes[:, 2]})
    good.to_csv(d / "good.csv", index=False)
    good[["x", "y", "value"]].to_csv(d / "no_z.csv", index=False)
    words = good.astype(object)
    words.loc[3, "value"] = "hot"
    words.to_csv(d / "words.csv", index=False)
    nan = good.copy()
    nan.loc[5, "z"] = np.nan
    nan.to_csv(d / "nan.csv", index=False)
    (d / "empty.csv").write_text("")
    (d / "header.csv").write_text("x,y,z,value\n")
    millimetres = good.copy()
    millimetres[["x", "y", "z"]] *= 1000.0
    millimetres.to_csv(d / "millimetres.csv", index=False)
    (d / "garbage.csv").write_bytes(b"\xc1" + rng.bytes(2047))
    return d


def _case_paths(root: Path, case: str) -> tuple[Path, Path, Path]:
    folder = root / "".join(c if c.isalnum() else "-" for c in case)
    folder.mkdir()
    (folder / "cwd").mkdir()
    return folder, folder / "cwd", folder / "cache"


def _run_case(case: str, inputs: Path, root: Path):
    make = {**CATALOGUE, **NOT_ERRORS}[case][0]
    folder, cwd, cache_folder = _case_paths(root, case)
    results = folder / "results"
    settings = dict(BASE)
    if callable(make):
        settings.update(make(inputs))
    else:
        settings.update(TANK)
        if make in ("file", "inside-file"):
            (folder / "a-file").write_text("keep me")
            results = folder / "a-file" if make == "file" else folder / "a-file" / "results"
        elif make == "read-only":
            (folder / "read-only").mkdir()
            (folder / "read-only").chmod(0o555)
            results = folder / "read-only" / "results"
        elif make == "existing":
            results.mkdir()
            (results / "keep.txt").write_text("keep me")
            settings["budget"] = "-1"
    before = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    overrides = [f"{key}={value}" for key, value in settings.items()] + [f"cache_dir={cache_folder}"]
    done = run(results, *overrides, cwd=cwd)
    after = sorted(p.relative_to(folder) for p in folder.rglob("*"))
    return done, before, after


ROOT_WRITES_ANYWHERE = hasattr(os, "geteuid") and os.geteuid() == 0  # permissions do not stop root


@pytest.fixture(scope="module")
def catalogue(inputs, tmp_path_factory, request):
    """Every catalogue case (and the mesh with a hole) as its own CLI process, a few at a time."""
    root = tmp_path_factory.mktemp("catalogue")
    selected = {item.callspec.params.get("case") for item in request.session.items if hasattr(item, "callspec")}
    cases = [case for case in [*CATALOGUE, *NOT_ERRORS] if (case in selected or case in NOT_ERRORS)
             and not (ROOT_WRITES_ANYWHERE and case == "results_dir: read-only folder")]
    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(zip(cases, pool.map(lambda case: _run_case(case, inputs, root), cases), strict=True))


# Every 6th case runs in the default run, the others with -m slow: each case is a CLI process, and the
# 50 of them were CI's largest cost (tests/test_preflight.py checks every setting in-process).


@pytest.mark.parametrize("case", [pytest.param(case, marks=() if index % 6 == 0 else pytest.mark.slow)
                                  for index, case in enumerate(CATALOGUE)])
def test_bad_input_is_one_line_exit_2_and_nothing_is_written(case, catalogue):
    if case not in catalogue:
        pytest.skip("running as root, which writes into read-only folders")
    done, before, after = catalogue[case]
    assert done.returncode == 2, f"exit {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert_matches(CATALOGUE[case][1], lines[0][len("error: "):])
    assert "Traceback" not in done.stderr + done.stdout
    assert done.stdout == ""  # nothing ran: no progress line, no Hydra launch log
    assert after == before  # nothing written: no results_dir, no cache, nothing in the cwd


def assert_matches(pattern: str, message: str) -> None:
    import re

    assert re.fullmatch(f".*{pattern}.*", message), f"{message!r} does not match {pattern!r}"


def test_a_mesh_with_holes_runs_and_says_so(catalogue):
    done, _, after = catalogue["mesh with a hole"]
    assert done.returncode == 0, done.stderr[-2000:]
    assert "warning: mesh file" in done.stderr and "is not watertight" in done.stderr
    assert "1 trials: 1 ran" in done.stdout
    assert any(str(p).endswith(".parquet") and p.parts[0] == "results" and len(p.parts) == 2 for p in after)


def test_hydra_full_error_shows_the_traceback_too(tmp_path):
    results = tmp_path / "results"
    done = run(results, "trials=1", "planner=random", "budget=-2", "scene.facets=300", HYDRA_FULL_ERROR="1")
    assert done.returncode == 2
    assert "Traceback" in done.stderr and "InputError" in done.stderr
    assert done.stderr.splitlines()[-1] == "error: budget=-2.0, expected a positive flight time in s"
    assert not results.exists()


def teardown_module(module):
    if FIGURES:
        print("\nkill/resume figures:")
        for name, figures in FIGURES.items():
            print(f"  {name}: {json.dumps(figures)}")
