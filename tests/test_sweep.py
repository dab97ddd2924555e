"""The Hydra sweep end to end: every config composes and instantiates, the smoke sweep runs on the real
joblib launcher with 2 workers, records are tidy Parquet, reruns resume, failures are recorded."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh
from hydra import compose, initialize_config_module
from hydra.utils import instantiate

from ipp.records import COLUMNS, read_metadata
from ipp.sweep import _call, component, config_hash, trial_streams

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "ipp" / "conf"


def options(group):
    return sorted(path.stem for path in (CONF / group).glob("*.yaml"))


def composed(*overrides, hydra=False):
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=hydra)


def sweep(results, *overrides, cwd=ROOT, check=True, source=ROOT):
    """Run ``python -m ipp.sweep`` as a user would, in its own process (with the ``ipp`` package in ``source``)."""
    env = {**os.environ, "PYTHONPATH": str(source)}
    done = subprocess.run([sys.executable, "-m", "ipp.sweep", f"results_dir={results}", *overrides], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=600)
    if check and done.returncode != 0:
        raise AssertionError(f"sweep failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return done


def test_config_groups_are_the_documented_ones():
    assert options("scene") == ["airliner", "cylinder", "file"]
    assert options("field") == ["csv", "gp", "heat", "thermal"]
    assert options("map") == ["dense", "lowrank"]
    assert options("library") == ["lattice", "shell"]
    assert options("protocol") == ["authors", "paper"]
    assert options("prior") == ["identity", "lbmatern", "matern_euclidean", "mgp", "spd"]
    assert options("planner") == ["coverage", "global", "ipp", "mcts", "random"]
    assert options("experiment") == ["airliner", "planners", "priors", "smoke"]
    assert (ROOT / "conf").resolve() == CONF  # the top-level conf/ is the packaged one


@pytest.mark.parametrize("planner", ["ipp", "coverage", "random"])
def test_every_planner_config_instantiates(planner):
    built = instantiate(composed(f"planner={planner}").planner)
    assert built.name == planner


def test_scene_sensor_field_and_prior_configs_instantiate(tmp_path):
    cfg = composed("scene.facets=300", "prior=mgp")
    scene = instantiate(component(cfg, "scene"))
    camera = instantiate(cfg.sensor)
    assert scene.name == "cylinder" and camera.frequency == 0.2 and cfg.budget == 120.0
    streams = trial_streams(0, 0)
    truth = _call(component(cfg, "field"), streams["field"], scene=scene)
    assert truth.shape == (scene.n_facets,) and truth.max() == 1.0
    traces = []
    for prior in options("prior"):
        node = component(composed(f"prior={prior}"), "prior")  # without the keys the sweep reads (prior.learn)
        built = _call(node, streams["prior"], scene=scene)
        assert built.cov.shape == (scene.n_facets, scene.n_facets)
        traces.append((prior, built.trace))
    matched = dict(traces)
    assert matched["identity"] == pytest.approx(matched["mgp"], rel=1e-9)
    assert matched["spd"] == pytest.approx(matched["mgp"], rel=1e-9)
    airliner = composed("scene=airliner")
    assert airliner.budget == 240.0 and instantiate(component(airliner, "scene")).n_facets > 3000


def test_experiment_presets_compose():
    assert composed("experiment=planners", hydra=True).hydra.sweeper.params.planner == "ipp,coverage,random"
    assert composed("experiment=priors", hydra=True).hydra.sweeper.params.prior == "mgp,identity,spd"
    launcher = composed(hydra=True).hydra.launcher
    assert launcher._target_.endswith("JoblibLauncher") and launcher.n_jobs == 2
    assert composed("experiment=airliner").scene._target_ == "ipp.scenes.airliner"
    smoke = composed("experiment=smoke")
    assert smoke.trials == 2 and smoke.budget == 20.0 and smoke.experiment_name == "smoke"
    assert composed("budget=50", "scene=airliner").budget == 50.0  # the command line beats the scene


def test_config_hash_ignores_only_the_trial_and_where_things_go():
    base = composed()
    assert config_hash(base) == config_hash(composed("trial=3", "trials=5", "results_dir=/elsewhere", "n_jobs=1",
                                                     "rerun_stale=true"))
    assert config_hash(base) != config_hash(composed("budget=60"))
    assert config_hash(base) != config_hash(composed("planner.sigma=2.0"))


def test_trial_streams_are_common_across_planners_and_distinct_across_trials():
    a, b, c = trial_streams(0, 1), trial_streams(0, 1), trial_streams(0, 2)
    assert a["field"].random() == b["field"].random()
    assert trial_streams(0, 1)["noise"].random() != c["noise"].random()
    assert set(a) == {"field", "prior", "noise", "planner"}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    """The CI smoke sweep: 3 planners × 2 trials, 20 s budget, joblib launcher with 2 workers."""
    results = tmp_path_factory.mktemp("smoke") / "results"
    done = sweep(results, "experiment=smoke", "n_jobs=2", cwd=tmp_path_factory.mktemp("elsewhere"))
    return results, done


def test_smoke_sweep_writes_one_tidy_parquet_file_per_trial(smoke):
    results, done = smoke
    assert "[ipp] sweep of 6 trials on 2 workers" in done.stdout
    assert "6/6 trials done, 0 failed" in done.stdout
    assert f"python -m analysis.figures {results}" in done.stdout
    files = sorted(results.glob("*.parquet"))
    assert len(files) == 6
    table = pd.read_parquet(results)
    assert list(table.columns) == list(COLUMNS)
    assert not any(isinstance(dtype, pd.CategoricalDtype) for dtype in table.dtypes)
    assert table.groupby(["planner", "trial"]).size().to_dict() == {(p, t): 5 for p in ("coverage", "ipp", "random")
                                                                    for t in (0, 1)}
    assert set(table.experiment) == {"smoke"} and set(table.scene) == {"cylinder"}
    assert table.t.max() <= 20.0 and (table.clearance >= 0.6).all()
    meta = read_metadata(files[0])
    for key in ("config", "config_hash", "code_version", "git_sha", "versions", "prior_min_eigenvalue",
                "prior_correction", "status", "wall_s", "final_min_eigenvalue", "final_symmetry_error", "fallbacks",
                "numeric_env", "numeric_env_id", "not_settings", "load"):  # numeric_env..: tests/test_provenance.py
        assert key in meta
    assert all(len(meta["load"][k]) == 3 and min(meta["load"][k]) >= 0 for k in ("start", "end"))  # os.getloadavg
    assert len(meta["code_version"]) == 64 and isinstance(meta["fallbacks"], int)
    assert len({read_metadata(f)["code_version"] for f in files}) == 1  # one sweep, one code version
    assert meta["status"] == "ok" and meta["covariance_ok"] is True
    assert meta["final_min_eigenvalue"] is None  # computed only for a map that fails the PSD check


def test_smoke_sweep_uses_common_random_numbers(smoke):
    results, _ = smoke
    truths = {}
    for maps in (results / "_aux").glob("*.maps.parquet"):
        trial = int(maps.name.split("-trial")[1][:3])
        truths.setdefault(trial, []).append(pd.read_parquet(maps).truth.to_numpy())
    for fields in truths.values():
        assert len(fields) == 3
        for other in fields[1:]:
            np.testing.assert_array_equal(fields[0], other)  # every planner maps the same field
    assert not np.array_equal(truths[0][0], truths[1][0])


def test_rerun_resumes_without_duplicating(smoke, tmp_path):
    results = tmp_path / "results"  # a copy: the other tests of the module read the smoke sweep as it ran
    shutil.copytree(smoke[0], results)
    before = len(pd.read_parquet(results))
    done = sweep(results, "experiment=smoke", "n_jobs=2")
    assert "6 trials: 0 ran, 6 already complete, 0 failed" in done.stdout
    assert len(pd.read_parquet(results)) == before
    # One more trial of one planner: only the new one runs (random: the cheapest to run).
    done = sweep(results, "experiment=smoke", "planner=random", "trials=3", "n_jobs=2")
    assert "3 trials: 1 ran, 2 already complete, 0 failed" in done.stdout
    assert len(pd.read_parquet(results)) == before + 5


def test_a_failing_trial_is_recorded_and_the_sweep_exits_non_zero(tmp_path):
    # Bad settings are caught before any job now (exit 2, tests/test_reliability.py); what is left to fail in a
    # trial is the world: here the aux folder is a file, so writing a trial's maps fails after its mission.
    results = tmp_path / "results"
    results.mkdir()
    (results / "_aux").write_text("not a folder")
    done = sweep(results, "planner=random,coverage", "trials=1", "budget=10", "scene.facets=300", check=False)
    assert done.returncode == 1
    assert "2 trials: 0 ran, 0 already complete, 2 failed" in done.stdout
    failures = sorted((results / "_failed").glob("*.json"))
    assert len(failures) == 2 and not list(results.glob("*.parquet"))
    record = json.loads(failures[0].read_text())
    assert record["status"] == "failed" and "_aux" in record["error"] and "Traceback" in record["traceback"]


def test_user_mesh_and_fea_field_run_through_the_sweep(tmp_path):
    """scene=file + field=csv as an engineer would: a CAD part in millimetres and its nodal temperatures."""
    part = trimesh.creation.box((6000.0, 4000.0, 5000.0))
    part.apply_translation([0, 0, 2500.0])
    vertices, faces = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=1800.0)
    part = trimesh.Trimesh(vertices, faces)
    part.export(tmp_path / "part.stl")
    nodes, _ = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=500.0)  # FEA-dense nodes
    pd.DataFrame({"x": nodes[:, 0], "y": nodes[:, 1], "z": nodes[:, 2], "value": 20 + nodes[:, 2] / 100}).to_csv(
        tmp_path / "temps.csv", index=False)
    results = tmp_path / "results"
    sweep(results, "scene=file", f"scene.path={tmp_path / 'part.stl'}", "scene.scale=0.001",
          "scene.unmapped_below=0.01",
          "field=csv", f"field.path={tmp_path / 'temps.csv'}", "field.scale=0.001", "planner=random,coverage",
          "trials=1", "budget=15", "n_jobs=1")
    table = pd.read_parquet(results)
    assert set(table.scene) == {"part"} and set(table.planner) == {"random", "coverage"}
    assert table.sort_values("t").groupby("planner").trace.apply(lambda s: s.is_monotonic_decreasing).all()


def test_figures_and_notebook_come_out_of_the_smoke_sweep(smoke, tmp_path):
    """What CI checks: the analysis CLI draws the paper's figures from the real sweep, and the notebook
    runs top to bottom on it."""
    import nbformat
    from nbclient import NotebookClient

    results, _ = smoke
    out = tmp_path / "figures"
    done = subprocess.run([sys.executable, "-m", "analysis.figures", str(results), "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    for stem in ["fig4_cylinder_mgp", *(f"fig5_cylinder_{p}_trial0" for p in ("coverage", "ipp", "random"))]:
        for suffix in (".png", ".pdf"):
            assert (out / f"{stem}{suffix}").stat().st_size > 5000, stem
    summary = pd.read_csv(out / "summary.csv", keep_default_na=False, na_values=[""])
    assert set(summary.planner) >= {"ipp", "coverage", "random"}
    # Real recorded configs: the trials of a planner are one setting (trial, seed and paths are not settings),
    # and the planners' settings differ only under planner.*, so ipp pairs with each baseline, once per trial.
    assert summary["config"].isna().all()
    diffs = summary[summary["baseline"].notna()]
    trials = pd.read_parquet(results).trial.nunique()  # 2, or 3 after test_rerun_resumes_without_duplicating
    assert set(diffs["baseline"]) == {"coverage", "random"} and (diffs["n"] == trials).all()
    assert (summary.loc[summary["baseline"].isna(), "fallbacks"] >= 0).all()
    notebook = nbformat.read(ROOT / "analysis" / "explore.ipynb", as_version=4)
    os.environ["IPP_RESULTS"] = str(results)
    try:
        client = NotebookClient(notebook, timeout=300, kernel_name="python3",
                                resources={"metadata": {"path": str(ROOT)}})
        client.execute()
    finally:
        os.environ.pop("IPP_RESULTS")
    errors = [output for cell in notebook.cells for output in cell.get("outputs", []) if output.output_type == "error"]
    assert not errors


@pytest.mark.slow  # the recipe's sweep and figures; the smoke sweep's figures stay in CI (test_figures_and_...)
def test_experiment_recipe_runs_sweep_and_figures(tmp_path):
    """experiments/fig4_planners.sh end to end, shrunk by overrides to one cheap trial."""
    results = tmp_path / "fig4"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run(["bash", str(ROOT / "experiments" / "fig4_planners.sh"), str(results), "trials=1",
                           "planner=random", "budget=10", "scene.facets=300"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert len(list(results.glob("*.parquet"))) == 1
    assert (results / "_figures" / "summary.csv").exists()


# ---------------------------------------------------------------------------------------------------------
# code versions: recorded, reported on resume, rerun on request; fallbacks recorded and counted
# ---------------------------------------------------------------------------------------------------------

TINY = ("planner=random,coverage", "trials=1", "budget=10", "scene.facets=300", "n_jobs=1")


def test_code_version_hashes_the_package_source_without_git(tmp_path):
    """A copy of the package outside any repository (as CI's non-editable install is) hashes like the package;
    changing a .py file changes it, anything else does not."""
    import shutil

    from ipp import sweep as sweep_module

    copy = tmp_path / "site-packages" / "ipp"
    shutil.copytree(ROOT / "ipp", copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert sweep_module.source_hash(copy) == sweep_module.code_version()
    (copy / "conf" / "notes.yaml").write_text("x: 1\n")
    assert sweep_module.source_hash(copy) == sweep_module.code_version()
    (copy / "mission.py").write_text((copy / "mission.py").read_text() + "\n# a fix\n")
    assert sweep_module.source_hash(copy) != sweep_module.code_version()


@pytest.mark.slow  # three sweeps over an edited copy of the package (about 30 s alone)
def test_a_rerun_after_a_code_change_reports_stale_trials_and_rerun_stale_reruns_them(tmp_path):
    """The sweep runs from a copy of the package (like a non-editable install); a bug fix in the copy makes the
    complete trials stale: a rerun keeps them and says so once, rerun_stale=true reruns them."""
    import shutil

    from ipp.sweep import source_hash

    source = tmp_path / "install"
    shutil.copytree(ROOT / "ipp", source / "ipp", ignore=shutil.ignore_patterns("__pycache__"))
    before = source_hash(source / "ipp")
    results = tmp_path / "results"
    sweep(results, *TINY, source=source, cwd=tmp_path)
    files = sorted(results.glob("*.parquet"))
    assert len(files) == 2 and {read_metadata(f)["code_version"] for f in files} == {before}
    assert "from another code version" not in sweep(results, *TINY, source=source, cwd=tmp_path).stdout

    mission = source / "ipp" / "mission.py"
    mission.write_text(mission.read_text() + "\n# a bug fix\n")
    after = source_hash(source / "ipp")
    done = sweep(results, *TINY, source=source, cwd=tmp_path)
    assert "2 trials: 0 ran, 2 already complete, 0 failed" in done.stdout
    assert done.stdout.count("from another code version") == 1  # once per sweep, in the summary
    assert "2 complete trials are from another code version" in done.stdout and "rerun_stale=true" in done.stdout
    assert {read_metadata(f)["code_version"] for f in files} == {before}  # kept by default

    done = sweep(results, *TINY, "rerun_stale=true", source=source, cwd=tmp_path)
    assert "2 trials: 2 ran, 0 already complete, 0 failed" in done.stdout
    assert "2 complete trials from another code version ran again" in done.stdout
    assert sorted(results.glob("*.parquet")) == files  # same config hash: the same files, rewritten
    assert {read_metadata(f)["code_version"] for f in files} == {after}
    done = sweep(results, *TINY, "rerun_stale=true", source=source, cwd=tmp_path)
    assert "2 trials: 0 ran, 2 already complete, 0 failed" in done.stdout  # nothing stale is left


def test_rerun_stale_must_be_a_boolean(tmp_path):
    done = sweep(tmp_path / "results", *TINY, "rerun_stale=maybe", check=False)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == ["error: rerun_stale='maybe', expected true or false"]
    assert not (tmp_path / "results").exists() or not list((tmp_path / "results").glob("*.parquet"))


def test_fallbacks_are_recorded_printed_and_counted(tmp_path, monkeypatch, capsys):
    """A mission whose planner fell back twice: fallbacks=2 in the metadata, a warning naming the trial, and
    the progress line and the summary count it."""
    import dataclasses

    from omegaconf import OmegaConf

    import ipp.mission
    from ipp import progress
    from ipp import sweep as sweep_module

    real = ipp.mission.run_mission

    def falling_back(*args, **kwargs):
        result = real(*args, **kwargs)
        notes = ["replan 0: CMA-ES abandoned (test)", "replan 1: trajectory repaired (test)"]
        return dataclasses.replace(result, planner_notes=notes, fallbacks=2)

    monkeypatch.setattr(ipp.mission, "run_mission", falling_back)
    cfg = composed("planner=random", "trials=1", "budget=10", "scene.facets=300", f"results_dir={tmp_path}")
    outcome = sweep_module.run_trial(cfg)
    assert outcome == sweep_module.Outcome("ok", 2)
    (path,) = tmp_path.glob("*.parquet")
    meta = read_metadata(path)
    assert meta["fallbacks"] == 2 and len(meta["planner_notes"]) == 2
    assert "2 planner fallback(s)" in capsys.readouterr().err
    assert sweep_module.run_trial(cfg) == sweep_module.Outcome("skipped", 2)  # the kept trial's count

    state = tmp_path / "_hydra" / "progress.json"
    state.parent.mkdir()
    state.write_text(json.dumps({"total": 3, "started": 0.0}))
    (state.parent / "progress.log").write_text("")
    monkeypatch.setenv(sweep_module.PROGRESS_ENV, str(state))
    for outcome in (sweep_module.Outcome("ok", 2), sweep_module.Outcome("stale", 0), sweep_module.Outcome("ok", 1)):
        progress.report_progress(outcome)
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(", elapsed")[0] for line in lines] == [
        "[ipp] 1/3 trials done, 0 failed, 2 fallbacks in 1 trials",
        "[ipp] 2/3 trials done, 0 failed, 2 fallbacks in 1 trials",
        "[ipp] 3/3 trials done, 0 failed, 3 fallbacks in 2 trials"]
    config = OmegaConf.create({"results_dir": str(tmp_path), "hydra": {"sweep": {"dir": str(state.parent)}}})
    progress.SweepProgress().on_multirun_end(config)
    summary = capsys.readouterr().out
    assert "3 trials: 2 ran, 1 already complete, 0 failed, 3 fallbacks in 2 trials" in summary
    assert "1 complete trials are from another code version" in summary
