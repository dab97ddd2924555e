"""analysis.dispatch: two folders of one sweep compared trial by trial (issue 24, item 1), on the shared tiny real sweep
(ipp and random on the smoke tank) and on a copy of it with one trial's decision and values changed by hand."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from _tiny_sweep import ROOT, tiny_sweep

from analysis import dispatch, load


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """The tiny sweep's trial files without the hand-made failed record (a copy: the tests edit theirs)."""
    folder = tmp_path_factory.mktemp("dispatch") / "a"
    shutil.copytree(tiny_sweep(tmp_path_factory) / "results", folder, ignore=shutil.ignore_patterns("_*"))
    return folder


def _edit(path, **changes):
    """Rewrite one trial file with columns changed (``column=function of the old array``), metadata kept."""
    table = pq.read_table(path)
    for column, change in changes.items():
        index = table.schema.get_field_index(column)
        table = table.set_column(index, column, pa.array(change(table[column].to_numpy())))
    pq.write_table(table, path)


def test_a_folder_against_itself_is_identical(results):
    table, provenance = dispatch.compare(results, results, [5.0, 10.0])
    assert provenance["A"] == provenance["B"] and len(table) == 2 * 2 * 2  # 2 planners × 2 metrics × 2 times
    assert (table.identical == table.n).all() and (table.max_rel_diff == 0).all()
    assert (table["mean"] == 0).all() and table.zero_inside.all()


def test_a_moved_pose_and_value_are_found(results, tmp_path):
    copy = tmp_path / "b"
    shutil.copytree(results, copy)
    (path,) = [p for p in load.trial_files(copy) if "-random-" in p.name]
    before = load.read_trial(path)
    _edit(path, x=lambda x: x + np.r_[0.0, np.full(len(x) - 1, 1e-6)], trace=lambda y: y * (1 + 1e-3))
    table, _ = dispatch.compare(results, copy, [10.0])
    random, ipp = table[table.planner == "random"], table[table.planner == "ipp"]
    assert (random.identical == 0).all() and (ipp.identical == ipp.n).all()  # a pose 1e-6 m away: another decision
    trace = random[random.metric == "trace"].iloc[0]
    expected = -1e-3 * float(dispatch.value(before, "trace", 10.0))  # A − B with B 0.1 % higher, one trial
    assert trace["mean"] == pytest.approx(expected, rel=1e-9) and np.isnan(trace.half)  # n = 1: no interval
    assert random[random.metric == "rmse"].iloc[0]["mean"] == 0


def test_the_relative_difference_of_identical_decisions(results, tmp_path):
    copy = tmp_path / "b"
    shutil.copytree(results, copy)
    (path,) = [p for p in load.trial_files(copy) if "-ipp-" in p.name]
    _edit(path, rmse=lambda y: y * (1 + 2e-12))
    table, _ = dispatch.compare(results, copy, [10.0])
    ipp = table[table.planner == "ipp"].iloc[0]
    assert ipp.identical == 1 and ipp.max_rel_diff == pytest.approx(2e-12, rel=1e-3)


def test_bad_folders_exit_2_with_one_line(results, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    done = subprocess.run([sys.executable, "-m", "analysis.dispatch", str(results), str(empty)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stderr.strip().count("\n") == 0 and "no trial files" in done.stderr
    mixed = tmp_path / "mixed"
    shutil.copytree(results, mixed)
    (path,) = [p for p in load.trial_files(mixed) if "-ipp-" in p.name]
    table = pq.read_table(path)
    meta = load.read_metadata(path) | {"numeric_env_id": "another machine"}
    pq.write_table(table.replace_schema_metadata({b"ipp": json.dumps(meta)}), path)
    with pytest.raises(ValueError, match="2 values of numeric_env_id"):
        dispatch.trials(mixed)


def _second_setting(folder, prefix, alias):
    """Beside every trial of ``folder``, the same trial at another setting (planner.max_range = 99; with ``alias``
    also the pre-issue-25 alias options.max_range, as old records carry it) whose first pose is 1e-6 m away (another
    decision), written as ``<prefix><stem>.parquet``."""
    for path in load.trial_files(folder):
        table, meta = pq.read_table(path), load.read_metadata(path)
        meta["config"]["planner"]["max_range"] = 99.0
        if alias:
            meta["config"]["options"] = {"max_range": 99.0}
        x = table["x"].to_numpy() + np.r_[1e-6, np.zeros(len(table) - 1)]
        table = table.set_column(table.schema.get_field_index("x"), "x", pa.array(x))
        pq.write_table(table.replace_schema_metadata({b"ipp": json.dumps(meta)}), folder / f"{prefix}{path.name}")


def test_a_folder_of_two_settings_per_planner_pairs_each_setting_with_its_own(results, tmp_path):
    """A sweep over planners.all.max_range=16,99 holds two trials per (prior, planner, trial): each pairs with the
    trial of its own setting in the other folder, whatever the file names' order and although the older folder's
    records also carry the options.* alias (the old key (prior, planner, trial) kept the last file of each: here A's
    99 m trial against B's 16 m one, a decision "differing" in every trial)."""
    a, b = tmp_path / "a", tmp_path / "b"
    shutil.copytree(results, a)
    shutil.copytree(results, b)
    _second_setting(a, "zz-", alias=True)
    _second_setting(b, "aa-", alias=False)
    table, _ = dispatch.compare(a, b, [10.0])
    assert len(table) == 2 * 2 * 2  # 2 planners × 2 settings × 2 metrics × 1 time
    assert (table.identical == table.n).all() and (table.n == 1).all() and (table.max_rel_diff == 0).all()
    assert sorted(set(table.setting)) == ["planner.max_range=16", "planner.max_range=99"]
    copy = tmp_path / "twice"
    shutil.copytree(a, copy)
    (path,) = [p for p in load.trial_files(copy) if p.name.startswith("zz-") and "-ipp-" in p.name]
    shutil.copy(path, copy / f"zz{path.name}")
    with pytest.raises(ValueError, match="expected one file per trial"):
        dispatch.trials(copy)
