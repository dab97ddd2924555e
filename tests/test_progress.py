"""Sweep progress a person can read: one live progress line (in place on a terminal), Hydra's job listing in the
sweep folder's hydra.log instead of the console, a message before each one-off precomputation with an estimate
and after it with the time it took, and an ETA that leaves the one-offs out."""

from __future__ import annotations

import io
import json
import re
import threading
import time

import numpy as np
import pytest
from _tiny_sweep import tiny_sweep

from ipp import cache, progress
from ipp.trial import Outcome


class Terminal(io.StringIO):
    def isatty(self):
        return True


def progress_state(tmp_path, lines, total=10, workers=2, started=None):
    state = tmp_path / "progress.json"
    state.write_text(json.dumps({"total": total, "started": started or time.time() - 100, "workers": workers}))
    (tmp_path / "progress.log").write_text("".join(f"{line}\n" for line in lines))
    return state


def test_eta_leaves_out_the_one_off_precomputations(tmp_path):
    # trial 1 spent 60 of its 70 s computing caches; trials 2 and 3 took 10 and 14 s; one was already complete
    state = progress_state(tmp_path, ["ok 0 70.0 60.0", "ok 0 10.0 0.0", "skipped 0", "ok 1 14.0 0.0"])
    line = progress._progress_line(state)
    # median warm time 10 s (10, 10, 14) × 6 trials left / 2 at a time = 30 s (the old rule: 100 s / 4 × 6 = 2.5 min)
    assert line.startswith("[ipp] 4/10 trials done, 0 failed, 1 fallbacks in 1 trials, elapsed 1m40s, ETA 30s")
    assert progress._eta({"total": 10}, tmp_path / "none.log", 0) == "ETA after the first trial"
    # lines written before timings were recorded still count as outcomes
    assert progress._outcomes(tmp_path / "progress.log")[2] == Outcome("skipped", 0)


def test_progress_line_is_redrawn_in_place_on_a_terminal(tmp_path, monkeypatch):
    state = progress_state(tmp_path, [])
    monkeypatch.setenv(progress.PROGRESS_ENV, str(state))
    terminal = Terminal()
    monkeypatch.setattr("sys.stdout", terminal)
    progress.report_progress(Outcome("ok", 0), 12.0, 2.0)
    progress.report_progress(Outcome("failed", 0), 8.0, 0.0)
    text = terminal.getvalue()
    assert "\n" not in text and text.count("\r\033[K[ipp] ") == 2 and "2/10 trials done, 1 failed" in text
    # after the first: warm 10 s × 9 left / 2 = 45 s; after the second: median(10, 8) = 9 s × 8 / 2 = 36 s
    assert "ETA 45s" in text and text.endswith("ETA 36s")
    piped = io.StringIO()
    monkeypatch.setattr("sys.stdout", piped)
    progress.report_progress(Outcome("ok", 0), 5.0, 0.0)
    assert piped.getvalue().endswith("\n") and "\r" not in piped.getvalue()
    assert (tmp_path / "progress.log").read_text().splitlines() == ["ok 0 12.000 2.000", "failed 0 8.000 0.000",
                                                                    "ok 0 5.000 0.000"]


def test_a_one_off_is_announced_with_its_estimate_and_timed(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(cache.ONE_OFFS, "demo", cache.OneOff("demo table of {size} nodes", lambda n, w, k: 2e-3 * n / w,
                                                             "2 ms per node (test)"))
    before = cache.one_off_seconds()

    def compute():
        time.sleep(0.2)
        return {"x": np.arange(3)}

    out = cache.cached("demo", "k1", compute, directory=tmp_path, size=90_000, workers=2)
    assert out["x"].tolist() == [0, 1, 2]
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == ("[ipp] one-off, cached for later runs: demo table of 90000 nodes, ~1m30s on 2 processes "
                        "(estimate: 2 ms per node (test))")
    assert re.fullmatch(r"\[ipp\] one-off done: demo table of 90000 nodes in [0-9.]+ s "
                        r"\([0-9.]+ s CPU in this process\)", lines[1])
    after_miss = cache.one_off_seconds()
    assert after_miss - before >= 0.2  # the compute's sleep, however loaded the machine
    cache.cached("demo", "k1", compute, directory=tmp_path, size=90_000)  # a hit: silent, not counted
    assert capsys.readouterr().err == "" and cache.one_off_seconds() == after_miss
    cache.cached("other", "k1", lambda: {"x": np.zeros(1)}, directory=tmp_path)  # not a one-off kind: silent
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize(("facets", "rank", "measured"), [(7956, 260, 4.2), (100_406, 260, 60.3), (8052, 704, 17.8),
                                                      (32_028, 704, 74.6), (99_984, 704, 252.0)])
def test_the_laplace_beltrami_estimate_follows_the_measured_scale_curve(facets, rank, measured):
    """The basis's announced estimate against the README's scale curve (prior column, one thread, commit 72aec8b:
    tank K = 260, airliner K = 704): within 25 % at each size. A rate in F alone was 4× off between the two."""
    estimate = cache.ONE_OFFS["prior-basis:laplace_beltrami"].seconds(facets, 1, rank)
    assert abs(estimate / measured - 1) < 0.25


def test_a_prior_basis_miss_names_its_rank(small_tank, tmp_path, capsys):
    from ipp.priors import lbmatern_lowrank

    lbmatern_lowrank(small_tank, 12, cache=tmp_path)
    announced = capsys.readouterr().err.splitlines()[0]
    assert announced.startswith(f"[ipp] one-off, cached for later runs: low-rank prior basis: 12 Laplace–Beltrami "
                                f"eigenpairs of {small_tank.n_facets} facets, ~")


def test_waiting_for_another_process_is_said_and_counted(tmp_path, monkeypatch, capsys):
    import fcntl

    monkeypatch.setitem(cache.ONE_OFFS, "demo", cache.OneOff("demo table of {size} nodes", lambda n, w, k: 1.0, "test"))
    folder = tmp_path / "demo"
    folder.mkdir()
    holder = open(folder / "k2.lock", "w")  # another open file description: flock conflicts as across processes
    fcntl.flock(holder, fcntl.LOCK_EX)

    def other_process_finishes():
        time.sleep(0.3)
        cache._save_atomic(folder / "k2.npz", {"x": np.ones(2)})
        holder.close()

    threading.Thread(target=other_process_finishes).start()
    before = cache.one_off_seconds()
    out = cache.cached("demo", "k2", lambda: pytest.fail("computed twice"), directory=tmp_path, size=5)
    assert out["x"].tolist() == [1.0, 1.0]
    assert capsys.readouterr().err.splitlines() == ["[ipp] waiting for another process computing the demo table of "
                                                    "5 nodes"]
    assert cache.one_off_seconds() - before >= 0.25


def test_a_real_sweep_prints_one_progress_line_per_trial_and_keeps_hydras_listing_in_its_log(tmp_path_factory):
    root = tiny_sweep(tmp_path_factory)
    stdout, stderr = (root / "stdout.txt").read_text(), (root / "stderr.txt").read_text()
    assert "[HYDRA]" not in stdout + stderr and "#0 : " not in stdout
    (log,) = (root / "results" / "_hydra").glob("*/hydra.log")
    assert "Launching jobs" in log.read_text() and "#1 : " in log.read_text()
    assert re.search(r"^\[ipp\] 2/2 trials done, 0 failed, .*, ETA 0s$", stdout, re.M)
    assert stdout.count("trials done") == 2
    # the cold best-yaw table of this sweep's settings was announced with an estimate and timed (in a worker)
    assert re.search(r"one-off, cached for later runs: best-yaw table on \d+ grid nodes, ~", stderr)
    assert "one-off done: best-yaw table" in stderr
    (state,) = (root / "results" / "_hydra").glob("*/progress.json")
    data = json.loads(state.read_text())
    assert data["workers"] == 2 and data["host"] and data["finished"] > data["started"] and data["one_off_s"] > 0


def test_a_one_off_inside_another_is_counted_once(tmp_path, monkeypatch, capsys):
    """The mGP prior's miss computes the geodesics (another one-off) inside it: its seconds count once."""
    for kind in ("outer", "inner"):
        monkeypatch.setitem(cache.ONE_OFFS, kind, cache.OneOff(kind, lambda n, w, k: 0.0, "test"))

    def inner():
        time.sleep(0.2)
        return {"x": np.zeros(1)}

    def outer():
        cache.cached("inner", "k", inner, directory=tmp_path)
        time.sleep(0.1)
        return {"y": np.zeros(1)}

    before = cache.one_off_seconds()
    cache.cached("outer", "k", outer, directory=tmp_path)
    spent = cache.one_off_seconds() - before
    assert 0.3 <= spent < 0.45  # 0.2 + 0.1 s once, not 0.2 + 0.3
    assert len(capsys.readouterr().err.splitlines()) == 4  # both announced and timed


def test_show_progress_prints_the_line_and_sets_the_workers_for_the_eta(tmp_path, monkeypatch, capsys):
    """For a launcher whose jobs print elsewhere (ipp.progress.show_progress): the line, and an ETA divided by
    the workers it says run at once (4 trials left × 10 s / 2 workers = 20 s)."""
    state = progress_state(tmp_path, ["ok 0 10.000 0.000"], total=5, workers=1)
    monkeypatch.setenv(progress.PROGRESS_ENV, str(state))
    progress.show_progress(workers=2)
    assert json.loads(state.read_text())["workers"] == 2
    assert capsys.readouterr().out.strip().endswith("ETA 20s")
    monkeypatch.delenv(progress.PROGRESS_ENV)
    progress.show_progress(workers=3)  # outside a sweep: nothing
    assert capsys.readouterr().out == ""
