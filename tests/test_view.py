"""The per-image frames a trial records (ipp.frames, _aux/<stem>.frames|seen.parquet) and the trial viewer
(python -m analysis.view) on a real tiny sweep: frames against the legacy snapshots and the records, the ragged
seen facets against the records' n_seen, the frame cap, and the viewer's self-contained page and its data."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
from _tiny_sweep import ROOT, tiny_sweep

from analysis import load, view
from ipp.frames import Frames, frame_cap


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return tiny_sweep(tmp_path_factory) / "results"


def ipp_stem(results):
    (path,) = [p for p in load.trial_files(results) if "-ipp-" in p.name]
    return path.stem


def test_frame_cap_bounds_the_store():
    assert frame_cap("all", 32, 2190) == 1826  # 32e6 // (8 × 2190): every image of any paper mission
    assert frame_cap("all", 32, 100_000) == 40  # a 100k-facet mesh: 40 frames, 32 MB
    assert frame_cap(10, 32, 100_000) == 10 and frame_cap(100, 1, 100_000) == 2  # never below first + final
    for bad, match in ((1, "records.frames=1"), ("some", "records.frames='some'"), (True, "records.frames=True")):
        with pytest.raises(ValueError, match=re.escape(match)):
            frame_cap(bad, 32, 10)
    with pytest.raises(ValueError, match=re.escape("records.frames_mb=0")):
        frame_cap("all", 0, 10)


def test_spaced_frames_keep_the_first_and_final_map():
    frames = Frames()

    class Map:
        def __init__(self, t):
            self.mean, self.variance = np.full(3, t), np.ones(3)

    for t in (0.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0):
        frames.add(t, [2, 1, 1], Map(t))
    assert frames.spaced(10).tolist() == list(range(7))
    # targets 0, 12.5, 25 → the last image at or before each: 1 (the second at t = 0), 3 (t = 10), 6 (t = 25)
    assert frames.spaced(3).tolist() == [1, 3, 6]
    seen, offsets = frames.ragged()
    assert offsets.tolist() == [0, 2, 4, 6, 8, 10, 12, 14] and seen[:2].tolist() == [1, 2]  # unique, sorted
    assert frames.mean[3].dtype == np.float32


def test_frames_match_the_records_and_the_legacy_snapshots(results):
    stem = ipp_stem(results)
    records = load.read_trial(results / f"{stem}.parquet")
    aux = load.aux_files(results, stem)
    frames = view.read_frames(aux.maps.parent, stem)
    maps, times = load.read_maps(aux.maps)
    assert len(frames["times"]) == len(records) and np.allclose(frames["times"], records["t"])
    assert frames["kept"].tolist() == list(range(len(records)))  # records.frames=all: every image
    assert frames["mean"].dtype == np.float32 and frames["mean"].shape == (len(records), len(maps))
    # float32 of the same maps: the first and the last frame are the start and end snapshots
    np.testing.assert_allclose(frames["mean"][0], maps["mean_start"], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(frames["variance"][-1], maps["var_end"], rtol=1e-6, atol=1e-7)
    assert times["end"] == frames["times"][-1]
    counts = np.diff(frames["offsets"])
    assert (counts <= records["n_seen"].to_numpy()).all() and (counts > 0).all()  # unique facets of each image
    # the variance falls only at facets an image saw (the prior correlates neighbours: never rises anywhere)
    assert (frames["variance"][1:] <= frames["variance"][:-1] + 1e-6).all()


def test_viewer_is_one_self_contained_file_with_the_trials_data(results, tmp_path):
    out = tmp_path / "trial.html"
    assert view.main([str(results), "--planner", "ipp", "--trial", "0", "--out", str(out)]) == 0
    text = out.read_text()
    assert 3e6 < len(text) < 6e6  # plotly.js inline (≈4.8 MB) + this trial's data
    assert not re.search(r"<script[^>]+src=", text)  # nothing loaded: plotly.js is inline (test_browser: no requests)
    data = json.loads(re.search(r'<script type="application/json" id="ipp-data">(.*?)</script>', text, re.S)[1])
    stem = ipp_stem(results)
    frames = view.read_frames(load.aux_files(results, stem).maps.parent, stem)
    mean = np.frombuffer(base64.b64decode(data["mean"]), dtype=np.float32).reshape(frames["mean"].shape)
    np.testing.assert_array_equal(mean, frames["mean"])
    assert data["n_images"] == len(frames["times"]) and data["frame_of"] == list(range(data["n_images"]))
    records = pd.read_parquet(results / f"{stem}.parquet")
    assert data["trace"] == pytest.approx(records["trace"].tolist(), rel=1e-12)


def test_viewer_bad_selection_is_one_line(results, tmp_path, capsys):
    done = subprocess.run([sys.executable, "-m", "analysis.view", str(results), "--planner", "ipp", "--trial", "7",
                           "--out", str(tmp_path / "x.html")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and not (tmp_path / "x.html").exists()  # the command as a user runs it
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("error: planner=ipp, trial=7: expected one trial") and "none matches" in line
    assert view.main([str(results), "--stem", "nope", "--out", str(tmp_path / "y.html")]) == 2
    assert capsys.readouterr().err.strip() == f"error: --stem 'nope': no trial file nope.parquet in {results}"
