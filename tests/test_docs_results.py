"""The results pages (``ipp docs-results``, analysis/docs_results.py) on the real tiny sweep of tests/_tiny_sweep.py:
the page's numbers against the trial Parquet files read here directly (zero-order hold and its exact integral by
hand, mean and Student-t CI, each formatted by analysis.numbers), its provenance against the trials' metadata, a
folder of two code versions refused, of two numeric environments warned about, bad input in one line with nothing
written, the README rewritten only between its markers; and the committed README's Fig. 4 table against the
committed docs/results page (committed files only)."""

from __future__ import annotations

import json
import math
import os
import shutil
import statistics
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from _tiny_sweep import FAILED, FAILURE, ROOT, tiny_sweep
from PIL import Image
from scipy import stats as sps

from analysis import docs_index, docs_provenance, docs_results
from analysis.numbers import format_mean_ci, format_number
from ipp.records import read_metadata, write_table

FIG4_START, FIG4_END = "<!-- results:fig4:start -->", "<!-- results:fig4:end -->"  # as README.md holds them
RUNS_START, RUNS_END = "<!-- results:runs:start -->", "<!-- results:runs:end -->"
LINK = "the run, its command and provenance: ["
PAGES = "pages (commit, the sweep's wall-clock span)"  # the experiments table's column


def _figures(folder: Path) -> None:
    """``ipp figures FOLDER --no-3d`` and ``ipp claims FOLDER --json FOLDER/_figures/claims.json``, in process."""
    import matplotlib

    from analysis import claims, figures

    matplotlib.use("Agg")
    assert figures.main([str(folder), "--no-3d"]) == 0
    assert claims.main([str(folder), "--json", str(folder / "_figures" / "claims.json")]) == 0


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """RESULTS_ROOT/tank: a copy of the tiny sweep's trial files and its failed record, with its figures, and the
    pages ``ipp docs-results RESULTS_ROOT --out OUT`` wrote from it."""
    results = tiny_sweep(tmp_path_factory) / "results"
    base = tmp_path_factory.mktemp("docs_results")
    folder = base / "root" / "tank"
    shutil.copytree(results, folder, ignore=shutil.ignore_patterns("_figures", "_report", "_hydra", "_aux"))
    _figures(folder)
    assert docs_results.main([str(base / "root"), "--out", str(base / "out")]) == 0
    return folder, base / "out", (base / "out" / "tank.md").read_text()


def _table(lines: list[str]) -> pd.DataFrame:
    """The first Markdown table in ``lines`` as text cells."""
    start = next(i for i, line in enumerate(lines) if line.startswith("|"))
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split(" | ")])
    return pd.DataFrame(rows[2:], columns=rows[0])


def _section(page: str, heading: str) -> list[str]:
    lines = page.splitlines()
    start = lines.index(heading)
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    return lines[start + 1:end]


def _trials(folder: Path) -> list[tuple[pd.DataFrame, dict]]:
    """Each trial file's records sorted by t (stable) and its metadata, read with pyarrow alone."""
    return [(pq.read_table(path).to_pandas().sort_values("t", kind="stable").reset_index(drop=True),
             read_metadata(path)) for path in sorted(folder.glob("*.parquet"))]


def _hold(records: pd.DataFrame, metric: str, at: float) -> float:
    """Zero-order hold by hand: the value of the last record with t <= at."""
    return float(records.loc[records["t"] <= at, metric].iloc[-1])


def _area(records: pd.DataFrame, metric: str, horizon: float) -> float:
    """Normalised area by hand: (1/T) · Σ y_i · (min(t_{i+1}, T) − t_i) over records before T, over y(0)."""
    t, y = records["t"].to_numpy(), records[metric].to_numpy()
    ends = np.minimum(np.append(t[1:], horizon), horizon)
    integral = sum(y[i] * (ends[i] - t[i]) for i in range(len(t)) if t[i] < horizon)
    return integral / horizon / _hold(records, metric, 0.0)


def _mean_ci(values: list[float]) -> str:
    """Mean and the Student-t 95 % half-width (n − 1 dof; none for n = 1) by the one number rule."""
    n = len(values)
    half = sps.t.ppf(0.975, n - 1) * np.std(values, ddof=1) / math.sqrt(n) if n > 1 else float("nan")
    return format_mean_ci(float(np.mean(values)), half)


def test_fig4_table_is_the_records_at_the_budget(sweep):
    folder, _, page = sweep
    block = docs_results.fig4_block(page, "tank.md")
    table = _table(block).set_index("planner")
    trials = _trials(folder)
    budget = float(trials[0][1]["budget"])
    assert budget == 10.0 and set(table.index) == {"ipp", "random"}
    for planner, row in table.iterrows():
        mine = [records for records, meta in trials if records["planner"].iloc[0] == planner]
        assert row["n"] == str(len(mine)) == "1"
        assert row["Tr(P) @10 s"] == _mean_ci([_hold(r, "trace", budget) for r in mine])
        assert row["RMSE @10 s"] == _mean_ci([_hold(r, "rmse", budget) for r in mine])
        assert row["fallbacks"] == "0"
    assert "Fig. 4 · smoke · cylinder · field heat · prior mgp" in block[0]


def test_summary_areas_and_paired_rows_are_the_records(sweep):
    folder, _, page = sweep
    lines = _section(page, "## Summary")
    groups = _table(lines).set_index("planner")
    paired = _table(lines[lines.index(next(x for x in lines if x.startswith("| field | prior | planner | baseline"))):])
    by = {records["planner"].iloc[0]: records for records, _ in _trials(folder)}
    for planner, records in by.items():
        assert groups.loc[planner, "Tr(P) area"] == _mean_ci([_area(records, "trace", 10.0)])
        assert groups.loc[planner, "RMSE area"] == _mean_ci([_area(records, "rmse", 10.0)])
    pair = paired.set_index(["planner", "baseline"]).loc[("ipp", "random")]
    assert pair["ΔTr(P) @10 s"] == _mean_ci([_hold(by["ipp"], "trace", 10) - _hold(by["random"], "trace", 10)])
    assert pair["ΔRMSE area"] == _mean_ci([_area(by["ipp"], "rmse", 10) - _area(by["random"], "rmse", 10)])
    claimed = _table(_section(page, "## Claims")).set_index(["claim", "metric", "stat"])
    assert claimed.loc[("ipp < random", "Tr(P)", "area"), "Δ (mean ± CI)"] == _mean_ci(
        [_area(by["ipp"], "trace", 10) - _area(by["random"], "trace", 10)])
    assert claimed.loc[("ipp < random", "Tr(P)", "area"), "verdict"] == "inconclusive"  # n = 1: no interval


def test_provenance_is_the_trials_metadata(sweep):
    folder, _, page = sweep
    metas = [meta for _, meta in _trials(folder)]
    made = "\n".join(_section(page, "## How it was made"))
    assert f"- **Command**: `{metas[0]['command']}`" in made and metas[0]["command"].startswith("python -m ipp.sweep")
    assert f"`{metas[0]['git_sha']}`" in made and f"`{metas[0]['code_version']}`" in made
    assert f"`{metas[0]['numeric_env_id']}`" in made and metas[0]["machine"]["cpu"] in made
    assert f"numpy {metas[0]['versions']['numpy']}" in made
    starts = [datetime.fromisoformat(m["started_utc"]) for m in metas]
    span = max(s + timedelta(seconds=m["wall_s"]) for s, m in zip(starts, metas, strict=True)) - min(starts)
    assert f"the sweep's span {format_number(span.total_seconds())} s" in made
    total = sum(m["wall_s"] for m in metas)  # minutes beside the seconds from 60 s on (a loaded machine gets there)
    minutes = f" ({format_number(total / 60)} min)" if total >= 60 else ""
    assert f"{format_number(total)} s{minutes} in 2 trials" in made
    assert "cold in 2 of 2 trials" in made  # the tiny sweep's cache folder starts empty
    loads = [float(m["load"][k][0]) for m in metas for k in ("start", "end")]  # ipp.trial: os.getloadavg()
    assert f"median {format_number(statistics.median(loads))}, max {format_number(max(loads))}" in made
    assert f"- **Failed**: `{FAILED}`: {FAILURE['error']}" in made and "1 failed" in made
    assert "```{warning}" not in page  # one numeric environment, one set of packages


def test_figures_and_index(sweep):
    folder, out, page = sweep
    pngs = sorted(p.name for p in (folder / "_figures").glob("*.png"))
    assert pngs and sorted(p.name for p in (out / "tank").iterdir()) == pngs
    for name in pngs:
        assert (out / "tank" / name).read_bytes() == (folder / "_figures" / name).read_bytes()
        assert f"![{name[:-4]}](tank/{name})" in page
    index = (out / "index.md").read_text()
    assert index.startswith(docs_results.GENERATED) and "\ntank\n```" in index  # in the toctree
    rows = _table(_section(index, "## Experiments")).set_index("experiment")
    assert rows.loc["Fig. 4, 5: planners on the tank", PAGES] == "not yet generated on this code"  # a smoke run
    assert rows.loc["Benchmarks", PAGES] == "not yet generated on this code"  # no ipp bench folder here
    assert rows.loc["Low-rank map targets", PAGES].startswith("a benchmark table")  # lowrank.json has no page


def _copy(sweep, tmp_path: Path) -> Path:
    folder = tmp_path / "root" / "tank"
    shutil.copytree(sweep[0], folder)
    return folder


def _set_metadata(path: Path, **changes) -> None:
    """Rewrite a trial file's metadata, keeping its mtime (its figures stay newer than it)."""
    stat = path.stat()
    write_table(path, pq.read_table(path).to_pandas(), {**read_metadata(path), **changes})
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))


def test_two_code_versions_are_refused(sweep, tmp_path, capsys):
    folder = _copy(sweep, tmp_path)
    _set_metadata(sorted(folder.glob("*.parquet"))[0], code_version="0" * 64)
    assert docs_results.main([str(tmp_path / "root"), "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count("\n") == 0 and "trials of 2 code versions" in error and "000000000000 (1 trial)" in error
    assert not (tmp_path / "out").exists()


def test_two_numeric_environments_are_a_loud_warning(sweep, tmp_path):
    folder = _copy(sweep, tmp_path)
    first = sorted(folder.glob("*.parquet"))[0]
    recorded = read_metadata(first)["numeric_env_id"]
    _set_metadata(first, numeric_env_id="X86_V2|openblas 0.3.30 Prescott|1 thread")
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\n{FIG4_START}\nold\n{FIG4_END}\n")
    assert docs_results.main([str(tmp_path / "root"), "--out", str(tmp_path / "out"), "--readme", str(readme)]) == 0
    page = (tmp_path / "out" / "tank.md").read_text()
    warning = page.split("```{warning}\n", 1)[1].split("\n```", 1)[0]
    assert warning.startswith("The 2 trials mix 2 numeric environments:") and f"`{recorded}` (1 trial)" in warning
    assert f"**Warning**: {warning}" in docs_results.fig4_block(page, "tank.md")  # the README's table carries it
    assert f"**Warning**: {warning}" in readme.read_text()
    assert warning in (tmp_path / "out" / "index.md").read_text()


def test_bad_input_is_one_line_and_writes_nothing(sweep, tmp_path, capsys):
    out = tmp_path / "out"
    empty = tmp_path / "empty"
    empty.mkdir()
    folder = _copy(sweep, tmp_path)
    cases = [([str(tmp_path / "missing")], "not a folder"), ([str(empty)], "no trial files in it"),
             ([str(tmp_path / "root"), "--readme", str(tmp_path / "no-readme.md")], "not a file"),
             ([str(tmp_path / "root"), "--headline", "nope", "--readme", str(tmp_path / "x")], "--headline nope")]
    for argv, expected in cases:
        assert docs_results.main([*argv, "--out", str(out)]) == 2
        error = capsys.readouterr().err.strip()
        assert error.startswith("error: ") and error.count("\n") == 0 and expected in error, error
    (tmp_path / "markerless.md").write_text("# no markers\n")
    assert docs_results.main([str(tmp_path / "root"), "--out", str(out), "--readme",
                              str(tmp_path / "markerless.md")]) == 2
    assert "expected one <!-- results:fig4:start --> line" in capsys.readouterr().err
    os.utime(sorted(folder.glob("*.parquet"))[0])  # a trial newer than its figures: they are stale
    assert docs_results.main([str(tmp_path / "root"), "--out", str(out)]) == 2
    assert "older than 1 trial file(s) of its folder: run `ipp figures" in capsys.readouterr().err
    (folder / "_figures" / "summary.csv").unlink()
    assert docs_results.main([str(tmp_path / "root"), "--out", str(out)]) == 2
    assert "summary.csv: missing, expected it from `ipp figures" in capsys.readouterr().err
    assert not out.exists() and (tmp_path / "markerless.md").read_text() == "# no markers\n"


def test_readme_changes_only_between_markers_and_stale_pages_go(sweep, tmp_path):
    _copy(sweep, tmp_path)
    out, readme = tmp_path / "docs" / "results", tmp_path / "README.md"
    before, after = "# ipp\n\nText before.\n\n", "\nText after.\n"
    readme.write_text(f"{before}{FIG4_START}\nan old table\n{FIG4_END}{after}{RUNS_START}\nold runs\n{RUNS_END}\n")
    out.mkdir(parents=True)
    (out / "gone.md").write_text(docs_results.GENERATED + "\n# a folder no longer there\n")
    (out / "gone").mkdir()
    (out / "gone" / "f.png").write_bytes(b"png")
    (out / "own.md").write_text("# written by hand: kept\n")
    argv = [str(tmp_path / "root"), "--out", str(out), "--readme", str(readme)]
    assert docs_results.main(argv) == 0
    text = readme.read_text()
    assert text.startswith(before + FIG4_START + "\n") and f"{FIG4_END}{after}{RUNS_START}\n" in text
    index_runs = docs_results.between((out / "index.md").read_text(), "index", (RUNS_START, RUNS_END))
    assert docs_results.between(text, "README", (RUNS_START, RUNS_END)) == [  # the index's, linked from the README
        line.replace("](", "](docs/results/") for line in index_runs]
    page_block = docs_results.fig4_block((out / "tank.md").read_text(), "tank.md")
    assert docs_results.fig4_block(text, "README.md")[:len(page_block)] == page_block
    assert f"{LINK}docs/results/tank.md](docs/results/tank.md)." in text
    assert not (out / "gone.md").exists() and not (out / "gone" / "f.png").exists() and (out / "own.md").exists()
    snapshot = {p: p.read_bytes() for p in [readme, *out.rglob("*.*")]}
    assert docs_results.main(argv) == 0  # regenerating changes nothing
    assert {p: p.read_bytes() for p in [readme, *out.rglob("*.*")]} == snapshot


def test_several_roots_and_the_headline(sweep, tmp_path, capsys):
    folder = _copy(sweep, tmp_path)
    shutil.copytree(folder, tmp_path / "other" / "tank")
    out, readme = tmp_path / "out", tmp_path / "README.md"
    assert docs_results.main([str(tmp_path / "root"), str(tmp_path / "other"), "--out", str(out)]) == 2
    assert "page name tank twice" in capsys.readouterr().err and not out.exists()
    (tmp_path / "other" / "tank").rename(tmp_path / "other" / "fig4")
    readme.write_text(f"{FIG4_START}\n{FIG4_END}\n")
    argv = [str(tmp_path / "root"), str(tmp_path / "other"), "--out", str(out), "--readme", str(readme)]
    assert docs_results.main(argv) == 2  # two pages of one Fig. 4 table each, neither the Fig. 4 experiment's
    assert "--headline (none given): expected the page of one Fig. 4 table, one of tank, fig4" in (
        capsys.readouterr().err)
    for path in sorted((tmp_path / "other" / "fig4").glob("*.parquet")):  # as experiments/fig4_planners.sh runs it
        _set_metadata(path, job_overrides=[*read_metadata(path)["job_overrides"], "experiment=planners"])
    assert docs_results.main(argv) == 0
    assert "(out/fig4.md)." in readme.read_text() and sorted(p.name for p in out.glob("*.md")) == [
        "fig4.md", "index.md", "tank.md"]
    rows = _table(_section((out / "index.md").read_text(), "## Experiments")).set_index("experiment")
    metas = [read_metadata(path) for path in sorted((tmp_path / "other" / "fig4").glob("*.parquet"))]
    span = docs_provenance.sweep_span(metas) / 60
    assert rows.loc["Fig. 4, 5: planners on the tank", PAGES] == (
        f"[fig4](fig4.md) (`{metas[0]['git_sha'][:12]}`, {format_number(span)} min)")
    assert docs_results.main([*argv, "--headline", "tank"]) == 0 and "(out/tank.md)." in readme.read_text()


def test_mean_ci_cells_follow_the_number_rule():
    values = [1.0, 2.0, 4.5]
    half = float(sps.t.ppf(0.975, 2) * np.std(values, ddof=1) / math.sqrt(3))
    rows = pd.DataFrame({"planner": ["ipp"] * 2, "config": [""] * 2, "metric": ["trace", "rmse"],
                         "stat": ["value"] * 2, "t": [30.0] * 2, "n": [3] * 2, "mean": [np.mean(values) * 100, -0.0004],
                         "half": [half * 100, half / 1e4], "fallbacks": [2.0] * 2, "fallback_trials": [1.0] * 2})
    table = _table(docs_results.summary_block(rows, ["planner"], diff=False))
    assert list(table.columns) == ["planner", "n", "Tr(P) @30 s", "RMSE @30 s", "fallbacks"]
    # by hand: mean 2.5, s = √(6.5 / 2) = 1.8028, t(0.975, 2) = 4.3027: half = 4.3027 · 1.8028 / √3 = 4.4783
    assert abs(half - 4.4783) < 1e-4
    assert table.loc[0, "Tr(P) @30 s"] == "250 ± 448" == format_mean_ci(np.mean(values) * 100, half * 100)
    assert table.loc[0, "RMSE @30 s"] == "-0.000400 ± 0.000448"  # the interval at the mean's decimal place
    assert table.loc[0, "n"] == "3" and table.loc[0, "fallbacks"] == "2 in 1 trials"


def test_a_large_figure_is_downscaled_under_the_limit(tmp_path):
    noise = np.random.default_rng(7).integers(0, 256, size=(1000, 1000, 3), dtype=np.uint8)
    Image.fromarray(noise).save(tmp_path / "big.png")
    assert (tmp_path / "big.png").stat().st_size > docs_results.MAX_FIGURE_BYTES
    data, note = docs_results.figure_bytes(tmp_path / "big.png")
    assert len(data) <= docs_results.MAX_FIGURE_BYTES and "downscaled from 1000×1000 px" in note
    (tmp_path / "small.png").write_bytes(data)
    with Image.open(tmp_path / "small.png") as small:
        assert small.width == small.height == 700  # one step: each side × 0.7 brings 3 MB of noise under 2 MB


def test_provenance_by_hand():
    start = datetime(2026, 1, 1, 12, 0, 0, tzinfo=timezone.utc)  # as ipp.trial records started_utc
    metas = [{"started_utc": (start + timedelta(seconds=s)).isoformat(), "wall_s": w, "numeric_env_id": env,
              "versions": {"numpy": v}, "cache": cache}
             for s, w, env, v, cache in [(0, 100.0, "a", "2.0", {"state": "cold", "one_off_s": 30.0,
                                                                   "lookups": {"prior": {"computed": 1}}}),
                                         (50, 100.0, "a", "2.0", {"state": "warm", "lookups": {"prior": {"hit": 1}}}),
                                         (10, 20.0, "b", "2.1", {"state": "warm"})]]
    assert docs_provenance.wall_times(metas) == ("220 s (3.67 min) in 3 trials (median 100 s (1.67 min)); the "
                                                 "sweep's span 150 s (2.50 min), from 2026-01-01 12:00 UTC")
    assert docs_provenance.cache_state(metas) == ("cold in 1 of 3 trials (computed: prior ×1), warm in 2 of 3 "
                                                  "trials; one-off precomputations 30.0 s")
    warned = docs_provenance.mixing_warnings(metas)
    assert len(warned) == 2 and "2 numeric environments: `a` (2 trials); `b` (1 trial)" in warned[0]
    assert "2 versions of numpy: 2.0 (2 trials); 2.1 (1 trial)" in warned[1]
    assert docs_provenance.mixing_warnings(metas[:2]) == []
    assert docs_provenance.machine_load(metas) == "not recorded"
    loaded = [{**meta, "load": {"start": [s, 1.0, 1.0], "end": [e, 1.0, 1.0]}, "machine": {"cpus": 2}}
              for meta, (s, e) in zip(metas[:2], [(0.5, 9.6), (2.0, 3.0)], strict=True)]
    assert docs_provenance.machine_load([*loaded, metas[2]]) == (
        "1-min load average at the trials' starts and ends: median 2.50, max 9.60 (2 CPUs); 2 of 3 trials record it")
    assert docs_provenance.run_line(metas[1:], "x") == (
        "Run: the 2 trials of `x` at commit `unknown` on a machine not recorded; wall time 120 s (2.00 min) in 2 "
        "trials (median 60.0 s (1.00 min)); the sweep's span 140 s (2.33 min), from 2026-01-01 12:00 UTC; cache warm "
        "in 2.")


def test_committed_readme_table_is_the_committed_page():
    """The README's Fig. 4 table, between its markers, is the one on the committed results page it links (both
    written by ``ipp docs-results``): regenerate both, never edit one."""
    readme = (ROOT / "README.md").read_text()
    block = docs_results.fig4_block(readme, "README.md")
    pages = sorted((ROOT / "docs" / "results").glob("*.md"))
    with_table = [p.name for p in pages if FIG4_START in p.read_text()]
    if not any(line.startswith("|") for line in block):
        assert not with_table, (f"docs/results/{with_table} hold a Fig. 4 table, the README none: run `ipp "
                                "docs-results RESULTS_ROOT --readme README.md`")
        return
    links = [line for line in block if LINK in line]
    assert len(links) == 1, "the README's Fig. 4 table names no results page: regenerate it with ipp docs-results"
    target = links[0].split(LINK, 1)[1].split("]", 1)[0]
    page = ROOT / target
    assert page.is_file(), f"README's Fig. 4 table comes from {target}, which is not committed"
    page_block = docs_results.fig4_block(page.read_text(), target)
    assert block == [*page_block, "", links[0]], f"README's Fig. 4 table differs from {target}'s: regenerate both"
    assert _table(block).columns[0] == "planner" and len(_table(block)) >= 2  # a real table, not a stub


def test_twin_folders_under_two_numeric_environments_are_compared_on_both_pages(sweep, tmp_path):
    """Two folders of the same trial files and code version under two numeric environments (here: a copy whose
    records say another environment and whose random trial ends 0.1 % higher in Tr(P)) each get a section comparing
    them: identical decisions per planner, the paired difference A − B against analysis.dispatch.compare's, and the
    claims' verdicts."""
    from analysis import dispatch, load

    folder = _copy(sweep, tmp_path)
    twin = tmp_path / "root" / "tank_b"
    shutil.copytree(folder, twin)
    for path in sorted(twin.glob("*.parquet")):
        _set_metadata(path, numeric_env_id="X86_V2|openblas 0.3.30 Prescott|1 thread")
    (random_path,) = [p for p in twin.glob("*.parquet") if "-random-" in p.name]
    frame, meta = load.read_trial(random_path), read_metadata(random_path)
    table = pq.read_table(random_path).to_pandas()
    table["trace"] = table["trace"] * (1 + 1e-3)
    write_table(random_path, table, meta)
    _figures(twin)
    assert docs_results.main([str(tmp_path / "root"), "--out", str(tmp_path / "out")]) == 0
    page, other = ((tmp_path / "out" / f"{name}.md").read_text() for name in ("tank", "tank_b"))
    assert "[tank_b](tank_b.md)" in page and "[tank](tank.md)" in other
    lines = _section(page, "## Under another numeric environment")
    rows = _table(lines).set_index("planner")
    times = sorted(pd.read_csv(folder / "_figures" / "summary.csv").query("stat == 'value'")["t"].unique())
    expected, _ = dispatch.compare(folder, twin, [float(t) for t in times])
    assert rows.loc["ipp", "identical decisions"] == "1 of 1" and rows.loc["ipp", "largest rel. diff (identical)"] \
        == "0.0e+00"
    assert rows.loc["random", "identical decisions"] == "1 of 1"  # the same poses; only a value moved
    for t in times:
        want = expected.query(f"planner == 'random' and metric == 'trace' and t == {t}").iloc[0]
        assert want["mean"] == pytest.approx(-1e-3 * _hold(frame, "trace", t), rel=1e-9)
        cell = rows.loc["random", f"Tr(P) A − B @{t:g} s"]
        assert cell == format_mean_ci(want["mean"], want["half"]) + " **≠ 0**"  # one trial: no interval holds 0
        assert rows.loc["ipp", f"Tr(P) A − B @{t:g} s"] == "round-off"  # 0 exactly, no interval (n = 1)
    assert rows.loc["random", "largest rel. diff (identical)"] == "1.0e-03"
    verdicts = [{(c["claim"], c["metric"], c["stat"], c["t"], c["prior"], c["planner"]): c["verdict"]
                 for c in json.loads((f / "_figures" / "claims.json").read_text())} for f in (folder, twin)]
    changed = sum(verdicts[0][key] != verdicts[1].get(key) for key in verdicts[0])
    assert (f"All {len(verdicts[0])} claims made by both have the same verdict." in lines) == (changed == 0)
    assert sum(line.startswith("- ") for line in lines) == changed


def test_committed_readme_experiments_table_is_the_committed_index():
    """The README's experiments table (commands, pages, their commits and spans), between its markers, is the
    committed results index's, its links into docs/results/: both written by ``ipp docs-results``."""
    readme = docs_results.between((ROOT / "README.md").read_text(), "README.md", (RUNS_START, RUNS_END))
    index = docs_results.between((ROOT / "docs" / "results" / "index.md").read_text(), "index.md",
                                 (RUNS_START, RUNS_END))
    assert readme == [line.replace("](", "](docs/results/") for line in index], (
        "README's experiments table differs from docs/results/index.md's: run `ipp docs-results ROOT... --readme "
        "README.md`")
    assert list(_table(readme).experiment) == [title for title, _, _ in docs_index.EXPERIMENTS]


def test_a_benchmark_folder_makes_a_page_and_fills_the_index_rows(tmp_path, capsys):
    """A folder of ``python -m ipp.bench`` (its bench.json) is a page of ``ipp docs-results``; the experiments
    table links it from the benchmark rows; a file without the run record is a one-line error, nothing written.
    (The page's tables against a real run's printout: tests/test_bench.py::test_full_mode_writes_the_scale_curve.)"""
    from analysis import docs_bench

    bench = docs_bench.Bench(tmp_path, "bench", {"bench.json": {"scale": {}, "run": {"git_sha": "abcdef1234567890",
                                                                                      "wall_s": 120}}})
    rows = {r.split(" | ")[0].lstrip("| "): r for r in docs_index.runs_table([], "", [bench])[2:]}
    assert "[bench](bench.md) (`abcdef123456`, 2.00 min)" in rows["Scale curve"]
    assert rows["Benchmarks"].endswith("| not yet generated on this code |")
    root = tmp_path / "root"
    (root / "bench").mkdir(parents=True)
    (root / "bench" / "bench.json").write_text(json.dumps({"scale": {}}))
    out = tmp_path / "pages"
    assert docs_results.main([str(root), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bench.json: no 'run' or 'printed' record" in err
    assert not out.exists()
