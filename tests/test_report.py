"""The sweep report (python -m analysis.report) on a real tiny sweep: one offline folder (index.html, a scene PNG,
a viewer per group, one plotly.min.js), its sections in the reviewer's order, and its numbers against
analysis.stats / the records by the rule of analysis.numbers; the commands to reproduce against the sweep's own
command line; a failed trial is listed with its error at the top. The report is the one tests/_tiny_sweep.py
builds with `python -m analysis.report`."""

from __future__ import annotations

import html
import json
import re
import shlex

import pytest
from _tiny_sweep import FAILED, FAILURE, OVERRIDES, tiny_sweep
from matplotlib.image import imread

from analysis import claims, load, report, stats
from analysis.numbers import format_mean_ci, format_number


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
    assert files.count("scene-cylinder.png") == 1 and '<img src="scene-cylinder.png"' in page
    assert "<link" not in page and "@media print" in page  # the one stylesheet inlined, with its print layout
    for text in [page, *((out / v).read_text() for v in viewers)]:
        sources = re.findall(r'<script[^>]+src="([^"]+)"', text)
        assert sources and set(sources) == {"plotly.min.js"}
        assert "https://" not in "".join(re.findall(r'(?:src|href)="[^"]*"', text))
    assert sum(p.stat().st_size for p in out.iterdir()) < 6e6


def test_sections_and_numbers(built):
    results, _, page = built
    sections = ("Failed and skipped files", "Reproduce", "Claims", "Scenes", "Summary", "Curves",
                "Fallbacks and minimum clearance", "Trial viewers", "Run")
    at = [page.index(f">{section}</h2>") for section in sections]
    assert at == sorted(at)  # what went wrong and how to reproduce on top, then the claims first
    records = load.load_results(results)
    summary = stats.summary_table(records)
    row = summary[(summary["planner"] == "ipp") & (summary["baseline"] == "random") & (summary["stat"] == "area")
                  & (summary["metric"] == "trace")].iloc[0]
    assert f"P={row['p_improve']:.2f}" in page  # the probability of improvement, as summary_markdown writes it
    safety = report.safety_table(records).set_index("planner")
    for planner, trial in records.groupby("planner"):
        assert safety.loc[planner, "min_clearance_m"] == pytest.approx(trial["clearance"].min())
    assert f'<td class="num">{format_number(safety.loc["ipp", "min_clearance_m"])}</td>' in page
    assert "<th>min clearance [m]</th>" in page
    top = page[:page.index(">Claims</h2>")]
    assert f"{FAILED}: {html.escape(FAILURE['error'])}" in top and "1 failed trial(s)" in top
    meta = load.load_metadata(results)
    assert meta["code_version"].iloc[0][:12] in page
    (state,) = (results / "_hydra").glob("*/progress.json")
    sweep = json.loads(state.read_text())
    assert f"<td>{sweep['host']}</td>" in page and sweep["one_off_s"] > 0  # the tiny sweep's cold caches
    assert f'<td class="num">{format_number((sweep["finished"] - sweep["started"]) / 60)}</td>' in page


def test_every_number_follows_the_rule(built):
    """The summary's and the claims' cells are analysis.numbers' strings of the tables' values; nowhere an exponent
    or a long tail of digits (-0.001595)."""
    results, _, page = built
    records = load.load_results(results)
    summary = stats.summary_table(records)
    for _, row in summary[summary["baseline"] == ""].iterrows():
        assert f"<td>{format_mean_ci(row['mean'], row['half'])}</td>" in page
    table, _ = claims.evaluate(records)
    assert len(table) and all(f'<td class="num">{format_mean_ci(r["mean"], r["half"])}</td>' in page
                              for _, r in table.iterrows())
    assert page.count('<span class="verdict ') == len(table) + 4  # a badge per claim, four in the overview
    text = re.sub(r"<script.*?</script>|<style.*?</style>|<[^>]+>", " ", page, flags=re.S)
    assert not re.search(r"\d[eE][+-]\d", text)
    assert not re.search(r"\d\.\d{5,}", text)  # no unrounded float (a sha or hash has no decimal point)


def test_reproduce_names_the_recorded_commit_and_the_sweeps_own_command(built):
    """The commands block: the commit every trial recorded, the sweep's command line as the trials recorded it (the
    tiny sweep's own argv), this report's command; then trial 0 of each group alone by its job_overrides."""
    results, out, page = built
    blocks = [html.unescape(b.split("</pre>")[0]) for b in page.split('<pre class="commands">')[1:]]
    assert len(blocks) == 2
    block, single = blocks
    meta = load.load_metadata(results)
    (sha,) = set(meta["git_sha"])
    assert f"git checkout {sha}   # recorded by 2 of 2 trials" in block.splitlines()
    (command,) = {m["command"] for m in meta["meta"]}
    assert f"{command}   # recorded by 2 trials" in block.splitlines()
    words = shlex.split(command)
    assert words[:3] == ["python", "-m", "ipp.sweep"] and words[3:] == [f"results_dir={results}",
                                                                        f"cache_dir={results.parent / 'cache'}",
                                                                        *OVERRIDES]
    assert f"ipp report {results} --out {out}" in block
    assert "multirun.yaml:" not in block  # every trial recorded its command: no fallback
    lines = single.splitlines()
    assert len(lines) == 2
    for m in meta["meta"]:
        (planner,) = [w.split("=", 1)[1] for w in m["job_overrides"] if w.startswith("planner=")]
        rerun = "python -m ipp.sweep " + " ".join(shlex.quote(w) for w in m["job_overrides"])
        assert sum(line.startswith(rerun + "   # ") and line.endswith(f" · {planner}") for line in lines) == 1


def test_the_scene_picture_shows_the_mesh(built):
    _, out, _ = built
    image = imread(out / "scene-cylinder.png")[..., :3]
    assert image.shape[1] >= 800  # prints sharp at a page's width
    spread = image.max(axis=-1) - image.min(axis=-1)
    assert (spread > 0.25).mean() > 0.05  # the colour-mapped mesh, not a blank canvas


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
