"""analysis/: ZOH resampling, Student-t CIs, paired differences, the figures CLI and the notebook.

The references here are independent of analysis.stats: hand-computed numbers, plain-Python loops over the
synthetic records, and CI quantiles from a t table.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from analysis import load, stats

REPO = Path(__file__).resolve().parents[1]
T975 = {3: 3.182446305284263, 4: 2.7764451051977987}  # t.ppf(0.975, dof) from a t table
T95_3 = 2.353363434801823  # t.ppf(0.95, 3): the authors' 90 % band

# ---------------------------------------------------------------------------------------------------------
# Synthetic RESULTS_DIR following the sweep's layout
# ---------------------------------------------------------------------------------------------------------

RATES = {("ipp", "mgp"): 0.04, ("coverage", "mgp"): 0.02, ("random", "mgp"): 0.015, ("ipp", "identity"): 0.025}
TANK_BUDGET, AIR_BUDGET, TRIALS = 100.0, 240.0, 4
SHORT = ("coverage", 2)  # this tank trial stops at 90 s: ZOH must hold its last value to the budget


def icosphere(radius=5.0, center=(0.0, 0.0, 6.0)):
    """An icosahedron subdivided once: (42, 3) vertices, (80, 3) faces."""
    p = (1 + 5**0.5) / 2
    v = [(-1, p, 0), (1, p, 0), (-1, -p, 0), (1, -p, 0), (0, -1, p), (0, 1, p), (0, -1, -p), (0, 1, -p),
         (p, 0, -1), (p, 0, 1), (-p, 0, -1), (-p, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4), (11, 10, 2), (10, 7, 6),
         (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8), (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10),
         (8, 6, 7), (9, 8, 1)]
    verts = [np.array(x, float) / np.linalg.norm(x) for x in v]
    mid, faces = {}, []

    def midpoint(a, b):
        key = tuple(sorted((a, b)))
        if key not in mid:
            m = verts[a] + verts[b]
            verts.append(m / np.linalg.norm(m))
            mid[key] = len(verts) - 1
        return mid[key]

    for a, b, c in f:
        ab, bc, ca = midpoint(a, b), midpoint(b, c), midpoint(c, a)
        faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
    return np.array(verts) * radius + np.array(center), np.array(faces)


def write_parquet(path, df, meta):
    table = pa.Table.from_pandas(df, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), b"ipp": json.dumps(meta).encode()})
    pq.write_table(table, path)


def trial_arrays(planner, prior, trial, budget):
    """The synthetic curves of one trial: t every 5 s, trace and rmse decaying at a planner/prior rate."""
    end = budget - 10 if (planner, trial) == SHORT and budget == TANK_BUDGET else budget
    t = np.arange(0.0, end + 1e-9, 5.0)
    rng = np.random.default_rng([trial, len(planner), len(prior)])
    k = RATES[(planner, prior)] * (1 + 0.1 * rng.standard_normal())
    trace = 80.0 * np.exp(-k * t) + 0.5 * rng.random(len(t))
    trace[0] = 80.0  # every trial starts from the same prior trace
    rmse = 0.3 * np.exp(-0.5 * k * t) + 0.01 * rng.random(len(t))
    return t, trace, rmse


def trial_records(experiment, scene, planner, prior, trial, budget):
    t, trace, rmse = trial_arrays(planner, prior, trial, budget)
    ang = 0.3 * t / 5.0
    n = len(t)
    return pd.DataFrame({
        "experiment": experiment, "scene": scene, "field": "heat", "prior": prior, "planner": planner,
        "trial": np.int64(trial), "seed": np.int64(7), "config_hash": f"h{planner}{prior}",
        "t": t, "trace": trace, "rmse": rmse, "nll": -rmse, "x": 10 * np.cos(ang), "y": 10 * np.sin(ang),
        "z": 4.0 + t / 20, "yaw": ang + np.pi, "n_seen": np.arange(n, dtype="int64") * 3,
        "path_length": t * 2.0, "clearance": np.full(n, 3.0), "plan_s": np.full(n, 0.1),
        "replan": np.arange(n, dtype="int64") // 4,
    })


def write_aux(aux, stem, budget, scene_key):
    verts, faces = icosphere()
    centers = verts[faces].mean(axis=1)
    truth = (np.sin(centers[:, 0] / 2) + 1) / 2
    maps = pd.DataFrame({"facet": np.arange(len(faces), dtype="int64"), "truth": truth})
    for i, stage in enumerate(("start", "middle", "end")):
        maps[f"mean_{stage}"] = 0.5 + (truth - 0.5) * i / 2
        maps[f"var_{stage}"] = 1.82 * (1 - 0.45 * i) * np.ones(len(faces))
    times = {"start": 0.0, "middle": budget / 2, "end": budget}
    write_parquet(aux / f"{stem}.maps.parquet", maps, {"times": times, "scene_key": scene_key})
    t = np.arange(0.0, budget + 1e-9, 0.5)
    ang = 0.3 * t / 5.0
    path = pd.DataFrame({"t": t, "x": 10 * np.cos(ang), "y": 10 * np.sin(ang), "z": 4.0 + t / 20, "yaw": ang + np.pi})
    write_parquet(aux / f"{stem}.path.parquet", path, {})
    # Like the sweep: the file name holds a prefix of the key the maps' metadata gives.
    if not (aux / f"scene-{scene_key[:4]}.parquet").exists():
        tri = verts[faces].reshape(len(faces), 9)
        mesh = pd.DataFrame(tri, columns=[f"{a}{i}" for i in range(3) for a in "xyz"])
        mesh.insert(0, "facet", np.arange(len(faces), dtype="int64"))
        mesh["mapped"] = centers[:, 2] > 2.5
        write_parquet(aux / f"scene-{scene_key[:4]}.parquet", mesh, {"name": "tank", "scene_key": scene_key})


def trial_list():
    """(experiment, scene, planner, prior, trial, budget) of every synthetic trial."""
    out = [("paper", "tank", pl, pr, k, TANK_BUDGET) for (pl, pr) in RATES for k in range(TRIALS)]
    # A second scene with one trial per planner: curves without a CI band, no aux files.
    out += [("paper", "airliner", pl, "mgp", 0, AIR_BUDGET) for pl in ("ipp", "coverage")]
    return out


def stem_of(experiment, scene, planner, prior, trial):
    return f"{experiment}_{scene}_heat_{prior}_{planner}_s7_t{trial}"


def build_results(root: Path) -> Path:
    """3 planners × 4 trials on the tank (+ ipp with a 2nd prior), 2 single-trial airliner groups, aux files for
    the tank (random trial 0 lacks its path file), a failed trial, Hydra logs and a hidden temp file."""
    aux = root / "_aux"
    aux.mkdir(parents=True)
    for exp, scene, planner, prior, trial, budget in trial_list():
        stem = stem_of(exp, scene, planner, prior, trial)
        meta = {"config": {"planner": {"_target_": planner}, "budget": budget}, "config_hash": f"h{planner}{prior}",
                "git_sha": "abc", "versions": {"numpy": np.__version__}, "prior_min_eigenvalue": 1e-6,
                "prior_correction": 0.0, "status": "ok", "wall_s": 12.5, "budget": budget}
        write_parquet(root / f"{stem}.parquet", trial_records(exp, scene, planner, prior, trial, budget), meta)
        if scene == "tank":
            write_aux(aux, stem, budget, "k123456789abcdef0123")
    (aux / f"{stem_of('paper', 'tank', 'random', 'mgp', 0)}.path.parquet").unlink()
    (root / "_failed").mkdir()
    (root / "_failed" / "paper_tank_heat_mgp_ipp_s7_t9.json").write_text('{"status": "failed", "traceback": "x"}')
    (root / "_hydra").mkdir()
    (root / "_hydra" / "multirun.yaml").write_text("x: 1\n")
    (root / ".tmp-partial.parquet").write_bytes(b"not parquet")
    return root


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return build_results(tmp_path_factory.mktemp("sweep") / "results")


@pytest.fixture(scope="module")
def cli(results, tmp_path_factory):
    out = tmp_path_factory.mktemp("figs")
    proc = subprocess.run([sys.executable, "-m", "analysis.figures", str(results), "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    return proc, out


# ---------------------------------------------------------------------------------------------------------
# stats against hand computations
# ---------------------------------------------------------------------------------------------------------


def test_zoh_hand_example():
    t, y = [0.0, 5.0, 10.0], [3.0, 2.0, 1.0]
    got = stats.zoh(t, y, [-1.0, 0.0, 2.5, 5.0, 7.0, 10.0, 12.0])
    np.testing.assert_array_equal(got, [np.nan, 3, 3, 2, 2, 1, 1])
    # Unsorted input; among equal times the later record wins ("last record with t <= g").
    np.testing.assert_array_equal(stats.zoh([5.0, 0.0, 5.0], [2.0, 3.0, 9.0], [4.0, 5.0, 6.0]), [3, 9, 9])


def test_zoh_area_hand_example():
    t, y = [0.0, 5.0, 10.0], [4.0, 2.0, 1.0]
    assert stats.zoh_mean(t, y, 12.0) == pytest.approx((4 * 5 + 2 * 5 + 1 * 2) / 12)
    assert stats.zoh_mean(t, y, 7.0) == pytest.approx((4 * 5 + 2 * 2) / 7)
    assert stats.normalised_area(t, y, 12.0) == pytest.approx(32 / 12 / 4)
    assert math.isnan(stats.zoh_mean([1.0, 5.0], [1.0, 1.0], 10.0))  # undefined on [0, 1)


def test_time_grid_and_clip():
    np.testing.assert_array_equal(stats.time_grid(3.0), [0, 1, 2, 3])
    np.testing.assert_allclose(stats.time_grid(2.5, 1.0), [0, 1, 2, 2.5])
    assert stats.clip_times([30, 60, 120], 100.0) == [30.0, 60.0, 100.0]
    assert stats.clip_times([30, 60, 120], 60.0) == [30.0, 60.0]


def test_ci_halfwidth_hand():
    x = [1.0, 2.0, 3.0, 4.0]  # mean 2.5, sample std sqrt(5/3)
    assert stats.ci_halfwidth(x) == pytest.approx(T975[3] * math.sqrt(5 / 3) / 2, rel=1e-12)
    assert stats.ci_halfwidth(x, level=0.90) == pytest.approx(T95_3 * math.sqrt(5 / 3) / 2, rel=1e-12)
    assert math.isnan(stats.ci_halfwidth([1.0]))


def test_band_hand():
    rows = [dict(zip(load.GROUP, ("e", "s", "f", "p", "ipp", ""), strict=True), seed=0, trial=k, t=0.0, trace=v,
                 rmse=1.0)
            for k, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    b = stats.band(pd.DataFrame(rows))
    tr = b[b["metric"] == "trace"].iloc[0]
    assert (tr["n"], tr["mean"]) == (4, 2.5)
    assert tr["hi"] - tr["mean"] == pytest.approx(T975[3] * math.sqrt(5 / 3) / 2)
    assert b[b["metric"] == "rmse"].iloc[0]["half"] == 0.0


def test_resample_holds_last_value(results):
    records = load.load_results(results)
    res = stats.resample(records, step=1.0)
    short = res[(res["planner"] == SHORT[0]) & (res["trial"] == SHORT[1]) & (res["scene"] == "tank")]
    assert short["t"].max() == TANK_BUDGET and len(short) == TANK_BUDGET + 1
    _, trace, _ = trial_arrays("coverage", "mgp", SHORT[1], TANK_BUDGET)
    assert (short.loc[short["t"] >= 90, "trace"] == trace[-1]).all()
    assert (short.loc[(short["t"] >= 5) & (short["t"] < 10), "trace"] == trace[1]).all()


def test_paired_difference_known_offset():
    noise = [0.1, -0.1, 0.05, -0.05]
    rows = []
    for k in range(5):  # coverage trial 4 has no ipp partner: it must be left out
        base = dict(experiment="e", scene="s", field="f", prior="p", config="", pair_planner="h", seed=1, trial=k,
                    metric="trace", stat="value", t=30.0)
        rows.append({**base, "planner": "coverage", "value": 10.0 + k})
        if k < 4:
            rows.append({**base, "planner": "ipp", "value": 10.0 + k - 0.25 + noise[k]})
    d = stats.paired_differences(pd.DataFrame(rows), "ipp", ["coverage", "random"])
    assert len(d) == 1 and d.iloc[0]["baseline"] == "coverage" and d.iloc[0]["n"] == 4
    assert d.iloc[0]["mean"] == pytest.approx(-0.25)
    assert d.iloc[0]["half"] == pytest.approx(T975[3] * np.std(noise, ddof=1) / 2)


# ---------------------------------------------------------------------------------------------------------
# load
# ---------------------------------------------------------------------------------------------------------


def test_load_plain_dtypes(results):
    df = load.load_results(results)
    assert len(df) == sum(len(trial_arrays(pl, pr, k, b)[0]) for _, _, pl, pr, k, b in trial_list())
    assert df["stem"].nunique() == len(trial_list())
    for col in ["experiment", "scene", "field", "prior", "planner", "config_hash", "stem", "config", "code_version"]:
        # pandas >= 3 infers its "str" dtype, pandas 2 (Python 3.10) keeps object: either way strings only.
        assert pd.api.types.is_string_dtype(df[col]) and all(isinstance(v, str) for v in df[col]), col
    for col in ["trial", "seed", "n_seen", "replan"]:
        assert df[col].dtype == "int64", col
    assert df["t"].dtype == "float64" and df["budget"].dtype == "float64"
    assert not any(isinstance(d, pd.CategoricalDtype) for d in df.dtypes)
    meta = load.load_metadata(results)
    assert set(meta["status"]) == {"ok"} and len(meta) == len(trial_list())
    assert len(load.failed_trials(results)) == 1


def test_aux_files(results):
    aux = load.aux_files(results, stem_of("paper", "tank", "ipp", "mgp", 0))
    assert aux.missing() == []
    mesh = load.read_scene(aux.scene)
    assert mesh.triangles.shape == (80, 3, 3) and mesh.name == "tank"
    maps, times = load.read_maps(aux.maps)
    assert times == {"start": 0.0, "middle": 50.0, "end": 100.0} and len(maps) == 80
    assert load.aux_files(results, stem_of("paper", "tank", "random", "mgp", 0)).missing() == ["path"]
    assert load.aux_files(results, stem_of("paper", "airliner", "ipp", "mgp", 0)).missing() == ["maps", "path", "scene"]
    assert load.scene_file(results / "_aux", "k123456789abcdef0123") == aux.scene
    assert load.scene_file(results / "_aux", "other") is None


# ---------------------------------------------------------------------------------------------------------
# the CLI
# ---------------------------------------------------------------------------------------------------------

EXPECTED_FIGS = ["fig4_tank_mgp", "fig4_airliner_mgp", "fig6_tank_ipp", "fig5_tank_ipp_trial0",
                 "fig5_tank_coverage_trial0"]


def test_cli_writes_figures(cli):
    proc, out = cli
    assert proc.returncode == 0, proc.stderr
    for stem in EXPECTED_FIGS:
        png, pdf = out / f"{stem}.png", out / f"{stem}.pdf"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", stem
        assert pdf.read_bytes()[:5] == b"%PDF-", stem
        assert str(png) in proc.stdout and str(pdf) in proc.stdout
    assert not list(out.glob("fig5_tank_random*")) and not list(out.glob("fig5_airliner*"))
    assert "missing aux file(s) path" in proc.stdout  # random trial 0
    assert "no CI band" in proc.stdout  # the single-trial airliner groups
    assert (out / "summary.md").read_text().startswith("Mean ±")


def zoh_ref(t, y, g):
    """Plain-loop reference: the last record with t <= g."""
    return [yi for ti, yi in zip(t, y, strict=True) if ti <= g][-1]


def area_ref(t, y, horizon):
    """Plain-loop reference: each record holds until the next one, the last until the horizon."""
    total = 0.0
    for i, (ti, yi) in enumerate(zip(t, y, strict=True)):
        end = t[i + 1] if i + 1 < len(t) else horizon
        total += yi * (min(end, horizon) - ti)
    return total / horizon / y[0]


def reference_values(scene, planner, prior, metric, stat, when):
    budget = TANK_BUDGET if scene == "tank" else AIR_BUDGET
    trials = [k for _, sc, pl, pr, k, _ in trial_list() if (sc, pl, pr) == (scene, planner, prior)]
    out = []
    for k in trials:
        t, trace, rmse = trial_arrays(planner, prior, k, budget)
        y = trace if metric == "trace" else rmse
        out.append(area_ref(t, y, budget) if stat == "area" else zoh_ref(t, y, when))
    return np.array(out)


def ci_ref(x):
    return T975[len(x) - 1] * np.std(x, ddof=1) / math.sqrt(len(x)) if len(x) > 1 else float("nan")


def test_cli_summary_matches_independent_computation(cli):
    proc, out = cli
    assert proc.returncode == 0, proc.stderr
    s = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values=[""])
    s["baseline"] = s["baseline"].fillna("")
    absolute = s[s["baseline"] == ""]
    # Tank: 4 groups × 2 metrics × (3 times + area); airliner: 2 groups × 2 × (3 + 1).
    assert len(absolute) == 4 * 2 * 4 + 2 * 2 * 4
    assert sorted(absolute.loc[absolute["scene"] == "tank", "t"].unique()) == [30, 60, 100]  # 120 clipped
    assert sorted(absolute.loc[absolute["scene"] == "airliner", "t"].unique()) == [30, 60, 120, 240]
    for _, r in absolute.iterrows():
        ref = reference_values(r["scene"], r["planner"], r["prior"], r["metric"], r["stat"], r["t"])
        assert r["n"] == len(ref)
        assert r["mean"] == pytest.approx(ref.mean(), rel=1e-9)
        if len(ref) > 1:
            assert r["half"] == pytest.approx(ci_ref(ref), rel=1e-9, abs=1e-12)
        else:
            assert math.isnan(r["half"])
    diffs = s[s["baseline"] != ""]
    # Paired, every pair of planners: ipp − coverage, ipp − random and coverage − random on the tank (mgp),
    # ipp − coverage on the airliner.
    assert set(zip(diffs["scene"], diffs["planner"], diffs["baseline"], strict=True)) == {
        ("tank", "ipp", "coverage"), ("tank", "ipp", "random"), ("tank", "coverage", "random"),
        ("airliner", "ipp", "coverage")}
    assert len(diffs) == 4 * 2 * 4 and set(diffs["prior"]) == {"mgp"}
    for _, r in diffs.iterrows():
        ref = reference_values(r["scene"], r["planner"], "mgp", r["metric"], r["stat"], r["t"])
        base = reference_values(r["scene"], r["baseline"], "mgp", r["metric"], r["stat"], r["t"])
        d = ref - base  # trials are listed in the same order (0..3) for both planners
        assert r["n"] == len(d) and r["mean"] == pytest.approx(d.mean(), rel=1e-9, abs=1e-12)
        if len(d) > 1:
            assert r["half"] == pytest.approx(ci_ref(d), rel=1e-9, abs=1e-12)


def test_cli_level_option(results, tmp_path):
    out = tmp_path / "figs"
    proc = subprocess.run([sys.executable, "-m", "analysis.figures", str(results), "--out", str(out), "--level", "0.9",
                           "--times", "20", "--no-3d"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    s = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values=[""])
    r = s[(s["scene"] == "tank") & (s["planner"] == "ipp") & (s["prior"] == "mgp") & (s["metric"] == "trace")
          & (s["stat"] == "value") & s["baseline"].isna()].iloc[0]
    ref = reference_values("tank", "ipp", "mgp", "trace", "value", 20.0)
    assert r["t"] == 20 and r["level"] == 0.9
    assert r["half"] == pytest.approx(T95_3 * np.std(ref, ddof=1) / 2, rel=1e-9)
    assert not list(out.glob("fig5_*"))


@pytest.mark.parametrize("kind", ["missing", "empty"])
def test_cli_bad_dir_exit_2(tmp_path, kind):
    bad = tmp_path / "nothing"
    if kind == "empty":
        (bad / "_aux").mkdir(parents=True)
    proc = subprocess.run([sys.executable, "-m", "analysis.figures", str(bad), "--out", str(tmp_path / "o")],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and str(bad) in lines[0]


def test_analysis_never_imports_ipp():
    """analysis reads records: importing it loads no ipp module. Its one import of ipp is settings.not_settings'
    fallback for files written before the sweep recorded which keys are not settings."""
    modules = [p.stem for p in (REPO / "analysis").glob("*.py") if p.stem != "__init__"]
    code = ("import sys; " + "; ".join(f"import analysis.{m}" for m in modules)
            + "; print(sorted(m for m in sys.modules if m.split('.')[0] == 'ipp'))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "[]", proc.stdout + proc.stderr
    found = [(p.name, line.strip()) for p in (REPO / "analysis").glob("*.py") for line in p.read_text().splitlines()
             if "import ipp" in line or "from ipp" in line]
    assert found == [("settings.py", "from ipp.sweep import NOT_SETTINGS  # old files only; never at import time")]


# ---------------------------------------------------------------------------------------------------------
# the notebook
# ---------------------------------------------------------------------------------------------------------

NOTEBOOK = REPO / "analysis" / "explore.ipynb"


def code_cells():
    nb = json.loads(NOTEBOOK.read_text())
    return nb, ["".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code"]


def test_notebook_is_valid_nbformat4():
    nb, sources = code_cells()
    assert nb["nbformat"] == 4 and "metadata" in nb and sources
    for cell in nb["cells"]:
        assert cell["cell_type"] in ("code", "markdown") and isinstance(cell["source"], list | str)
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and "execution_count" in cell
    for i, src in enumerate(sources):
        compile(src, f"explore.ipynb[{i}]", "exec")
    assert any("IPP_RESULTS" in s for s in sources)


def test_notebook_cells_run_in_order(results, monkeypatch):
    """Runs the code cells top to bottom in one namespace (what a kernel does, minus the kernel)."""
    pytest.importorskip("IPython", reason="IPython (for IPython.display) is not installed")
    monkeypatch.setenv("IPP_RESULTS", str(results))
    monkeypatch.setenv("MPLBACKEND", "Agg")
    namespace = {"__name__": "__main__"}
    for i, src in enumerate(code_cells()[1]):
        exec(compile(src, f"explore.ipynb[{i}]", "exec"), namespace)  # noqa: S102 - our own notebook
    assert len(namespace["records"]) > 0


def test_notebook_executes_with_nbclient(results, tmp_path):
    nbclient = pytest.importorskip("nbclient", reason="nbclient is not installed (add nbclient, nbformat, ipykernel)")
    nbformat = pytest.importorskip("nbformat", reason="nbformat is not installed")
    pytest.importorskip("ipykernel", reason="ipykernel is not installed")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    env_before = os.environ.get("IPP_RESULTS")
    os.environ["IPP_RESULTS"] = str(results)
    try:
        nbclient.NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}
                                ).execute()
    finally:
        if env_before is None:
            os.environ.pop("IPP_RESULTS")
        else:
            os.environ["IPP_RESULTS"] = env_before
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {})]
    assert images


def test_a_scene_flown_by_one_planner_and_prior_still_gets_its_curves():
    """The airliner's Fig. 8: one planner, one prior — a Fig. 4-style figure, but no Fig. 6 one."""
    import pandas as pd

    from analysis.figures import comparison_groups

    records = pd.DataFrame({"experiment": "airliner", "scene": "airliner", "field": "heat", "prior": "mgp",
                            "planner": "ipp", "trial": [0, 1]})
    assert comparison_groups(records, "planner") == [({"experiment": "airliner", "scene": "airliner",
                                                       "field": "heat", "prior": "mgp"}, ["ipp"])]
    assert comparison_groups(records, "prior") == []


# ---------------------------------------------------------------------------------------------------------
# no silent mixing: settings are groups, pairs are one-to-one, code versions and fallbacks are flagged
# ---------------------------------------------------------------------------------------------------------


def sweep_meta(planner, trial, budget, sigma=None, code="c0de", fallbacks=0):
    """Metadata as the sweep writes it: the resolved config (with the keys that are not settings), code version,
    fallbacks."""
    node = {"_target_": f"ipp.planners.{planner}", **({"sigma": sigma} if sigma is not None else {})}
    config = {"experiment_name": "paper", "budget": budget, "seed": 7, "trial": trial, "trials": TRIALS,
              "results_dir": "/somewhere", "cache_dir": None, "n_jobs": 2, "rerun_stale": False,
              "planner": node, "prior": {"_target_": "ipp.priors.mgp", "dof": 1.0}, "library": {"band": [3.0, 5.0]}}
    meta = {"config": config, "config_hash": f"{planner}{budget}{sigma}", "code_version": code, "status": "ok",
            "budget": budget}
    return meta if fallbacks is None else {**meta, "fallbacks": fallbacks}


def write_trials(root, planners, budgets, sigmas=(None,), **meta):
    """Trials 0..TRIALS-1 of each planner × budget × ipp sigma on the tank (mgp) into root; returns root."""
    root.mkdir(parents=True, exist_ok=True)
    for planner in planners:
        for budget in budgets:
            for sigma in sigmas if planner == "ipp" else (None,):
                for k in range(TRIALS):
                    stem = f"{stem_of('paper', 'tank', planner, 'mgp', k)}_b{budget:g}_s{sigma}"
                    extra = {key: value(planner, k) if callable(value) else value for key, value in meta.items()}
                    write_parquet(root / f"{stem}.parquet", trial_records("paper", "tank", planner, "mgp", k, budget),
                                  sweep_meta(planner, k, budget, sigma, **extra))
    return root


def diff_reference(budget, metric, stat, when, baseline="coverage"):
    """ipp − baseline per trial from the synthetic curves, plain loops."""
    out = []
    for k in range(TRIALS):
        a, b = trial_arrays("ipp", "mgp", k, budget), trial_arrays(baseline, "mgp", k, budget)
        ya, yb = (a[1], b[1]) if metric == "trace" else (a[2], b[2])
        if stat == "area":
            out.append(area_ref(a[0], ya, budget) - area_ref(b[0], yb, budget))
        else:
            out.append(zoh_ref(a[0], ya, when) - zoh_ref(b[0], yb, when))
    return np.array(out)


def test_setting_labels_name_the_settings_that_differ():
    a = {"budget": "60.0", "planner.sigma": "1.0", "scene.facets": "300"}
    b = {"budget": "120.0", "planner.sigma": "1.0", "scene.facets": "300"}
    assert load.setting_labels([a, b]) == ["budget=60", "budget=120"]
    assert load.setting_labels([a]) == [""]
    c = {**a, "planner.iterations": "5", "planner.sigma": "2.5"}
    assert load.setting_labels([a, c]) == ["planner.iterations=unset, planner.sigma=1", "planner.iterations=5, "
                                           "planner.sigma=2.5"]
    # Values shown as typed unless that makes two labels equal: then as recorded.
    assert load.setting_labels([{"x": "0.12345671"}, {"x": "0.12345674"}]) == ["x=0.12345671", "x=0.12345674"]
    assert load.setting_labels([{"x": "true"}, {"x": "null"}, {"x": '"s"'}]) == ["x=true", "x=null", "x=s"]


def test_settings_leave_out_what_is_not_a_setting():
    import ipp.sweep

    old = sweep_meta("ipp", 3, 60.0, sigma=1.5)  # written before the records said which keys are not settings
    assert load.not_settings(old) == tuple(ipp.sweep.NOT_SETTINGS)  # the one source: the sweep's constant
    flat = load.settings(old)
    assert flat == {"experiment_name": '"paper"', "budget": "60.0", "planner._target_": '"ipp.planners.ipp"',
                    "planner.sigma": "1.5", "prior._target_": '"ipp.priors.mgp"', "prior.dof": "1.0",
                    "library.band": "[3.0, 5.0]"}
    # A file that records the list is read by it, not by the installed constant: here "library" is not a setting
    # and "n_jobs" is (a recorded list from another version of the sweep).
    new = {**old, "not_settings": ["trial", "trials", "results_dir", "cache_dir", "rerun_stale", "seed", "library"]}
    assert load.settings(new) == {**{k: v for k, v in flat.items() if k != "library.band"}, "n_jobs": "2"}
    with pytest.raises(ValueError, match="not_settings='seed', expected a list of config keys"):
        load.settings({**old, "not_settings": "seed"})


def test_two_budgets_in_one_folder_are_two_groups_paired_one_to_one(tmp_path):
    """A sweep rerun into the same folder with budget=60: the budget=100 and budget=60 trials are separate groups
    (labelled), and ipp − coverage pairs each trial once within one budget (n = 4, never 4 × 2)."""
    root = write_trials(tmp_path / "results", ["ipp", "coverage"], [60.0, TANK_BUDGET])
    records = load.load_results(root)
    assert set(records["config"]) == {"budget=60", "budget=100"}
    assert records.groupby(["planner", "config"])["stem"].nunique().to_dict() == {
        (p, c): TRIALS for p in ("ipp", "coverage") for c in ("budget=60", "budget=100")}
    summary = stats.summary_table(records, times=[30.0])
    absolute = summary[summary["baseline"] == ""]
    assert set(zip(absolute["planner"], absolute["config"], strict=True)) == {
        (p, c) for p in ("ipp", "coverage") for c in ("budget=60", "budget=100")}
    assert (absolute["n"] == TRIALS).all()
    diffs = summary[summary["baseline"] != ""]
    assert set(zip(diffs["config"], diffs["baseline_config"], strict=True)) == {("budget=60", "budget=60"),
                                                                             ("budget=100", "budget=100")}
    assert (diffs["n"] == TRIALS).all() and len(diffs) == 2 * 2 * 2  # 2 budgets × 2 metrics × (30 s + area)
    for _, r in diffs.iterrows():
        budget = 60.0 if r["config"] == "budget=60" else TANK_BUDGET
        d = diff_reference(budget, r["metric"], r["stat"], r["t"])
        assert r["mean"] == pytest.approx(d.mean(), rel=1e-9, abs=1e-12)
        assert r["half"] == pytest.approx(ci_ref(d), rel=1e-9, abs=1e-12)
    text = stats.summary_markdown(summary)
    assert "| heat | mgp | ipp | budget=60 |" in text
    assert "| heat | mgp | ipp | budget=100 | coverage | budget=100 |" in text
    # The figure: one curve per planner and budget, the label in the legend.
    from analysis import figures

    bands = stats.band(stats.resample(records))
    ((name, fig, _),) = figures.curve_figures(bands, records, "planner")
    legend = sorted(t.get_text() for t in fig.legends[0].get_texts())
    assert legend == sorted(f"{label} [budget={b}] (n=4)" for label in ("IPP", "coverage") for b in (60, 100))


def test_trials_whose_settings_differ_beyond_the_planner_never_pair(tmp_path):
    root = write_trials(tmp_path / "a", ["ipp"], [60.0])
    write_trials(root, ["coverage"], [TANK_BUDGET])
    records = load.load_results(root)
    assert set(records["config"]) == {""}  # one setting per planner: nothing to label
    values = stats.trial_values(records, [30.0])
    assert len(stats.paired_differences(values)) == 0  # ipp at 60 s and coverage at 100 s differ in budget


def test_planner_settings_are_groups_each_paired_with_the_baseline(tmp_path):
    root = write_trials(tmp_path / "results", ["ipp", "coverage"], [TANK_BUDGET], sigmas=(1.0, 2.0))
    records = load.load_results(root)
    ipp = records[records["planner"] == "ipp"]
    assert set(ipp["config"]) == {"planner.sigma=1", "planner.sigma=2"}
    assert set(records.loc[records["planner"] == "coverage", "config"]) == {""}
    d = stats.paired_differences(stats.trial_values(records, [30.0]))
    assert set(zip(d["config"], d["baseline_config"], strict=True)) == {("planner.sigma=1", ""),
                                                                         ("planner.sigma=2", "")}
    assert (d["n"] == TRIALS).all()


def test_a_trial_twice_in_one_group_stops_with_one_line(tmp_path):
    import shutil

    root = write_trials(tmp_path / "results", ["ipp", "coverage"], [TANK_BUDGET])
    copy = root / "copied" / f"{stem_of('paper', 'tank', 'ipp', 'mgp', 1)}_again.parquet"
    copy.parent.mkdir()
    shutil.copy(next(root.glob(f"{stem_of('paper', 'tank', 'ipp', 'mgp', 1)}*.parquet")), copy)
    with pytest.raises(load.MixingError, match="seed 7 trial 1 of paper · tank · heat · mgp · ipp"):
        load.load_results(root)
    proc = subprocess.run([sys.executable, "-m", "analysis.figures", str(root), "--out", str(tmp_path / "o")],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("error: 2 trial files repeat a trial") and copy.stem in line


def test_paired_differences_refuse_many_to_many():
    rows = [dict(experiment="e", scene="s", field="f", prior="p", config="", pair_planner="h", seed=1, trial=k,
                 metric="trace", stat="value", t=30.0, planner=planner, value=float(k))
            for k in range(3) for planner in ("ipp", "coverage")]
    values = pd.DataFrame(rows)
    assert stats.paired_differences(values, "ipp", ["coverage"]).iloc[0]["n"] == 3
    doubled = pd.concat([values, values[values["planner"] == "coverage"]], ignore_index=True)
    with pytest.raises(ValueError, match="many-to-many"):
        stats.paired_differences(doubled, "ipp", ["coverage"])


def test_a_group_mixing_code_versions_is_flagged_once(tmp_path, capsys):
    root = write_trials(tmp_path / "results", ["ipp", "coverage"], [TANK_BUDGET],
                        code=lambda planner, k: "new" if planner == "coverage" or k < 2 else "old")
    records = load.load_results(root)
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["warning: paper · tank · heat · mgp · ipp: 4 trials from 2 code versions (new: 2, old: 2), kept "
                     "apart (groups labelled code_version=...); rerunning the sweep with rerun_stale=true brings them "
                     "to the current one"]
    # Never pooled: one group per code version, and ipp pairs only with coverage of its own version (new).
    trials = records.drop_duplicates("stem")
    assert trials.groupby(["planner", "config"]).size().to_dict() == {
        ("coverage", ""): 4, ("ipp", "code_version=new"): 2, ("ipp", "code_version=old"): 2}
    diffs = stats.paired_differences(stats.trial_values(records, [30.0]))
    assert set(diffs["config"]) == {"code_version=new"} and (diffs["n"] == 2).all()


def test_fallbacks_are_flagged_and_summarised(tmp_path, capsys):
    root = write_trials(tmp_path / "results", ["ipp", "coverage"], [TANK_BUDGET],
                        fallbacks=lambda planner, k: 3 if (planner, k) == ("ipp", 2) else 0)
    write_trials(tmp_path / "results", ["random"], [TANK_BUDGET], fallbacks=None)  # from before they were recorded
    records = load.load_results(root)
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["warning: paper · tank · heat · mgp · ipp: 3 planner fallbacks in 1 of 4 trials (see "
                     "planner_notes in their metadata)"]
    summary = stats.summary_table(records, times=[30.0])
    groups = summary[summary["baseline"] == ""].drop_duplicates("planner").set_index("planner")
    assert groups.loc["ipp", ["fallbacks", "fallback_trials"]].tolist() == [3, 1]
    assert groups.loc["coverage", ["fallbacks", "fallback_trials"]].tolist() == [0, 0]
    assert groups.loc[["random"], ["fallbacks", "fallback_trials"]].isna().all(axis=None)
    text = stats.summary_markdown(summary)
    assert "| 3 in 1 trials |" in text and "| not recorded |" in text
    out = tmp_path / "figs"
    proc = subprocess.run([sys.executable, "-m", "analysis.figures", str(root), "--out", str(out), "--no-3d"],
                          cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("planner fallbacks in 1 of 4 trials") == 1
    csv = pd.read_csv(out / "summary.csv")
    assert csv.loc[(csv["planner"] == "ipp") & csv["baseline"].isna(), "fallbacks"].eq(3).all()


def test_trials_without_a_recorded_config_are_flagged(tmp_path, capsys):
    root = write_trials(tmp_path / "results", ["ipp", "coverage"], [TANK_BUDGET])
    for path in root.glob("*coverage*.parquet"):  # as if written by something other than the sweep
        write_parquet(path, pq.read_table(path).to_pandas(), {"config_hash": "x", "status": "ok"})
    records = load.load_results(root)
    assert "warning: 4 trials record no config: grouped by their config_hash, never paired" in capsys.readouterr().err
    assert len(stats.paired_differences(stats.trial_values(records, [30.0]))) == 0


# ---------------------------------------------------------------------------------------------------------
# the arms of a comparison (analysis.arms) and the commands' convention (analysis.cli)
# ---------------------------------------------------------------------------------------------------------


def test_arms_order_pairs_and_colours_are_the_built_ins_then_sorted_names():
    from analysis import arms

    names = ["zeta", "random", "ipp", "alpha", "coverage", "ipp"]
    assert arms.order(names, "planner") == ["ipp", "coverage", "random", "alpha", "zeta"]
    assert arms.order(["spd", "mine", "mgp", "lbmatern", "identity"], "prior") == [
        "mgp", "identity", "spd", "lbmatern", "mine"]
    pairs = arms.pairs(names, "planner")
    assert len(pairs) == 5 * 4 // 2 and pairs[:3] == [("ipp", "coverage"), ("ipp", "random"), ("ipp", "alpha")]
    assert pairs[-1] == ("alpha", "zeta") and len(set(pairs)) == len(pairs)
    # built-ins keep the colours the figures always gave them, whatever else a figure holds; others take C4, C5, ...
    for figure in (["ipp", "coverage", "random"], names, ["random", "zeta"]):
        assert [arms.color_index(n, figure, "planner") for n in ("ipp", "coverage", "random")] == [0, 1, 2]
    assert [arms.color_index(n, names, "planner") for n in ("alpha", "zeta")] == [4, 5]
    assert arms.color_index("zeta", ["random", "zeta"], "planner") == 4
    assert arms.color_index("mgp", names, "prior") == 0 and arms.color_index("lbmatern", [], "prior") == 3
    with pytest.raises(ValueError, match="by='fleet', expected one of planner, prior"):
        arms.order(names, "fleet")


COMMANDS = {"figures": ["{missing}"], "claims": ["{missing}"], "report": ["{missing}", "--out", "{tmp}/r"],
            "view": ["{missing}", "--stem", "x", "--out", "{tmp}/v.html"], "ablation": ["table", "{missing}"],
            "beyond": ["fleet", "{missing}"], "dispatch": ["{missing}", "{missing}"]}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_is_main_argv_returning_0_on_help_and_2_with_one_line(name, tmp_path, capsys):
    """`ipp <command>` calls <module>.main(argv) in-process: --help returns 0 (no SystemExit), bad input returns 2
    with one `error:` line on stderr — a missing results folder, and an unknown option."""
    import importlib

    main = importlib.import_module(f"analysis.{name}").main
    assert main(["--help"]) == 0
    assert "usage: python -m analysis." + name in capsys.readouterr().out
    args = [a.format(missing=tmp_path / "missing", tmp=tmp_path) for a in COMMANDS[name]]
    for argv in (args, [*args, "--no-such-option"]):
        assert main(argv) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert line.startswith("error: "), line
