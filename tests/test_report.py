"""The sweep report (python -m analysis.report) on a real tiny sweep: one offline folder (index.html, a viewer per
group, one plotly.min.js), its sections, and its numbers against analysis.stats / the records; a failed trial is
listed with its error. The report is the one tests/_tiny_sweep.py builds with `python -m analysis.report`."""

from __future__ import annotations

import json
import re

import pytest
from _tiny_sweep import FAILED, FAILURE, tiny_sweep

from analysis import load, report, stats


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    root = tiny_sweep(tmp_path_factory)
    return root / "results", root / "report", (root / "report" / "index.html").read_text()


def test_the_folder_is_offline_and_self_contained(built):
    _, out, page = built
    files = sorted(p.name for p in out.iterdir())
    assert "index.html" in files and files.count("plotly.min.js") == 1
    viewers = [f for f in files if f.startswith("viewer-")]
    assert len(viewers) == 2 and all(f'href="{v}"' in page for v in viewers)  # trial 0 of each group
    for text in [page, *((out / v).read_text() for v in viewers)]:
        sources = re.findall(r'<script[^>]+src="([^"]+)"', text)
        assert sources and set(sources) == {"plotly.min.js"}
        assert "https://" not in "".join(re.findall(r'(?:src|href)="[^"]*"', text))
    assert sum(p.stat().st_size for p in out.iterdir()) < 6e6


def test_sections_and_numbers(built):
    results, _, page = built
    for section in ("Run", "Summary", "Claims", "Curves", "Fallbacks and minimum clearance", "Failed trials",
                    "Trial viewers"):
        assert f">{section}</h2>" in page
    records = load.load_results(results)
    summary = stats.summary_table(records)
    row = summary[(summary["planner"] == "ipp") & (summary["baseline"] == "random") & (summary["stat"] == "area")
                  & (summary["metric"] == "trace")].iloc[0]
    assert f"P={row['p_improve']:.2f}" in page  # the probability of improvement, as summary_markdown writes it
    safety = report.safety_table(records).set_index("planner")
    for planner, trial in records.groupby("planner"):
        assert safety.loc[planner, "min_clearance_m"] == pytest.approx(trial["clearance"].min())
    assert f"{safety.loc['ipp', 'min_clearance_m']:.4g}" in page
    assert f"{FAILED}</b>: {FAILURE['error']}" in page and "1 failed trial(s)" in page
    meta = load.load_metadata(results)
    assert meta["code_version"].iloc[0][:12] in page
    (state,) = (results / "_hydra").glob("*/progress.json")
    sweep = json.loads(state.read_text())
    assert f"<td>{sweep['host']}</td>" in page and sweep["one_off_s"] > 0  # the tiny sweep's cold caches
    assert f"{(sweep['finished'] - sweep['started']) / 60:.4g}" in page


def test_report_of_a_missing_folder_is_one_line(tmp_path, capsys):
    assert report.main([str(tmp_path / "nothing"), "--out", str(tmp_path / "o")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: results directory not found") and not (tmp_path / "o").exists()


def test_real_records_carry_their_provenance_to_the_analysis(built):
    """The tiny sweep's real files: the loader reads not_settings from the records, and every trial's numeric
    environment and package versions reach the records table (one environment: no warning)."""
    results, _, page = built
    records = load.load_results(results)
    meta = load.load_metadata(results)
    assert all(load.not_settings(m) == tuple(m["not_settings"]) and "seed" in m["not_settings"] for m in meta["meta"])
    env = meta["numeric_env_id"].iloc[0]
    assert env != load.UNRECORDED and (records["numeric_env_id"] == env).all()
    assert set(records["packages"]) == {json.dumps(meta["meta"].iloc[0]["versions"], sort_keys=True)}
    assert records.attrs["warnings"] == [] and records.attrs["skipped"] == [] and "warning:" not in page
