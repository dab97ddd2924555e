"""The sweep beyond one machine through submitit: the same ``python -m ipp.sweep`` through submitit's local
executor with real processes (slow: CI runs it with ``-m slow``), and the SLURM launcher config composed and
rendered into an sbatch script (no SLURM here). hydra-submitit-launcher is a test extra, so nothing here skips.
The Dask launcher: tests/test_cluster.py. Ray is not supported (docs/cluster.md says why)."""

import os
import subprocess
import sys
from pathlib import Path

import hydra_plugins.hydra_submitit_launcher  # noqa: F401  (a test extra: a missing plug-in fails, never skips)
import pandas as pd
import pytest
from hydra import compose, initialize_config_module
from hydra.utils import instantiate

ROOT = Path(__file__).resolve().parents[1]
TINY = ("trials=2", "planner=random", "budget=10", "scene.facets=300")


def composed(*overrides):
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


def sweep(results, *overrides, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "ipp.sweep", f"results_dir={results}", *overrides], cwd=cwd,
                          env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"sweep failed ({done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.mark.slow  # CI time; python -m pytest -m slow runs it
def test_submitit_local_launcher_runs_the_sweep_in_real_processes(tmp_path):
    results, cwd = tmp_path / "results", tmp_path / "elsewhere"
    cwd.mkdir()
    done = sweep(results, "hydra/launcher=local", *TINY, cwd=cwd)
    assert "[ipp] sweep of 2 trials on local (LocalLauncher)" in done.stdout
    assert "2 trials: 2 ran, 0 already complete, 0 failed" in done.stdout  # outcomes came back from the jobs
    assert len(list(results.glob("*.parquet"))) == 2
    table = pd.read_parquet(results)
    assert sorted(table.trial.unique()) == [0, 1] and set(table.planner) == {"random"}
    # submitit's folder (pickles, per-job logs) is inside results_dir/_hydra; nothing lands in the cwd.
    (sweep_dir,) = (results / "_hydra").iterdir()
    logs = sorted((sweep_dir / "submitit").glob("*/*_log.out"))
    assert len({path.parent for path in logs}) == 2  # one folder per job
    text = "".join(path.read_text() for path in logs)
    assert "Job completed successfully" in text and "2/2 trials done, 0 failed" in text  # progress in job logs
    assert not list(cwd.iterdir())


def test_the_default_stays_joblib_and_no_launcher_chokes_on_n_jobs():
    launcher = composed("n_jobs=3").hydra.launcher
    assert launcher._target_.endswith("JoblibLauncher") and launcher.n_jobs == 3
    for name, target in (("local", "LocalLauncher"), ("slurm", "SlurmLauncher")):
        launcher = composed(f"hydra/launcher={name}", "n_jobs=3").hydra.launcher
        assert launcher._target_ == f"hydra_plugins.hydra_submitit_launcher.submitit_launcher.{target}"
        assert "n_jobs" not in launcher and launcher.cpus_per_task == 1
    assert "n_jobs" not in composed("hydra/launcher=dask", "n_jobs=3").hydra.launcher


def test_the_launchers_are_the_supported_ones():
    """Every launcher config is one CI exercises (this file, tests/test_cluster.py); Ray's is gone."""
    configs = sorted(path.stem for path in (ROOT / "ipp" / "conf" / "hydra" / "launcher").glob("*.yaml"))
    assert configs == ["dask", "local", "slurm", "workers"]


def test_slurm_config_composes_into_an_sbatch_script(tmp_path, monkeypatch):
    """The real plugin builds its submitit executor from slurm.yaml; only the submission is intercepted."""
    import submitit

    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "srun").write_text("#!/bin/sh\nexit 1\n")  # submitit only checks that srun exists
    (fake / "srun").chmod(0o755)
    monkeypatch.setenv("PATH", f"{fake}{os.pathsep}{os.environ['PATH']}")
    executors = []
    monkeypatch.setattr(submitit.AutoExecutor, "map_array", lambda self, fn, *args: executors.append(self) or [])

    results = tmp_path / "results"
    cfg = composed("hydra/launcher=slurm", "hydra.launcher.partition=cpu", f"results_dir={results}")
    launcher = instantiate(cfg.hydra.launcher)
    assert type(launcher).__name__ == "SlurmLauncher"
    assert cfg.hydra.launcher._target_ == "hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher"
    launcher.setup(hydra_context=None, task_function=None, config=cfg)
    assert launcher.launch([["trial=0"], ["trial=1"]], initial_job_idx=0) == []
    (executor,) = executors
    folder = Path(executor.folder)
    assert folder.parent.name == "submitit" and folder.parents[2] == results / "_hydra"
    script = executor._executor._make_submission_file_text("python -m submitit.core._submit x", "uid")
    for line in ("#SBATCH --partition=cpu", "#SBATCH --cpus-per-task=1", "#SBATCH --mem=4GB",
                 "#SBATCH --time=60", "#SBATCH --job-name=ipp", "export OMP_NUM_THREADS=1"):
        assert line in script, line
    assert executor._executor.parameters["array_parallelism"] == 64

