"""The ``ipp`` command (ipp/cli.py): every subcommand from any folder, its help, exit codes passed through, no heavy
imports for ``ipp --help``, and ``ipp sweep --plugins DIR`` running a user's planner next to a built-in one."""

import importlib.util
import json
import os
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pandas as pd
import pytest

from ipp import cli, plugins

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "pandas", "hydra", "omegaconf", "trimesh", "matplotlib", "joblib")
TINY = ("experiment=smoke", "trials=1", "budget=10", "n_jobs=2", "library.yaw_spacing=3.0", "library.n_yaws=12")


def ipp(*arguments, cwd, env=None, timeout=300):
    """``ipp ARGUMENTS`` run from ``cwd`` (the module behind the console script, on this checkout)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-m", "ipp.cli", *arguments], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


def test_the_console_script_is_declared_and_installed():
    assert '[project.scripts]\nipp = "ipp.cli:main"' in (ROOT / "pyproject.toml").read_text()
    installed = [e for e in metadata.entry_points(group="console_scripts") if e.name == "ipp"]
    assert [e.value for e in installed] == ["ipp.cli:main"]


def test_help_lists_every_command_in_one_line_each_without_heavy_imports(tmp_path):
    code = ("import sys; from ipp.cli import main; code = main(['--help']); "
            f"print(code, sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    *page, last = done.stdout.strip().splitlines()
    assert last == "0 []"  # exit 0, and none of the heavy packages imported
    listed = [line.split()[0] for line in page if line.startswith("  ")]
    assert listed == list(cli.COMMANDS)
    assert {"sweep", "figures", "claims", "report", "view", "ablation", "beyond", "bench"} <= set(listed)


def test_unknown_or_missing_command_is_bad_input(tmp_path):
    unknown = ipp("fly", cwd=tmp_path)
    assert unknown.returncode == 2 and unknown.stderr.count("\n") == 1
    assert "ipp fly: unknown command, expected one of sweep," in unknown.stderr
    bare = ipp(cwd=tmp_path)
    assert bare.returncode == 2 and "commands:" in bare.stdout


def _module_exists(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        return False


HELPS = [(name,) for name in cli.COMMANDS] + [tuple(pair) for pair in cli.SUBCOMMANDS]


@pytest.mark.parametrize("words", HELPS, ids=" ".join)
def test_every_command_has_help_from_any_folder(words, tmp_path):
    command, _ = cli.resolve(words[0], list(words[1:]))
    assert _module_exists(command.module), f"{command.module} is not installed (pip install -e . in the repository)"
    done = ipp(*words, "--help", cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "usage" in done.stdout.lower() or "== Configuration groups ==" in done.stdout  # argparse's, or Hydra's page
    assert not list(tmp_path.iterdir())  # help writes nothing


def test_resolve_takes_the_nested_bench_lowrank_word():
    assert cli.resolve("bench", ["lowrank", "ratio"]) == (cli.SUBCOMMANDS["bench", "lowrank"], ["ratio"])
    assert cli.resolve("bench", ["--full"]) == (cli.COMMANDS["bench"], ["--full"])


def test_split_plugins_takes_every_form_anywhere():
    folders, rest = cli.split_plugins(["planner=a", "--plugins", "x,y", "--plugins=z", "trials=2"])
    assert folders == ["x", "y", "z"] and rest == ["planner=a", "trials=2"]
    for bad in (["--plugins"], ["--plugins", "--multirun"], ["--plugins=,"]):
        with pytest.raises(ValueError, match="expected --plugins DIR"):
            cli.split_plugins(bad)


def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path):
    results = tmp_path / "results"
    missing = ipp("sweep", "--plugins", str(tmp_path / "nowhere"), f"results_dir={results}", cwd=tmp_path)
    assert missing.returncode == 2 and missing.stderr.strip().count("\n") == 0, missing.stderr
    assert missing.stderr.startswith(f"error: --plugins: plug-in folder '{tmp_path / 'nowhere'}' does not exist")
    budget = ipp("sweep", "budget=-5", f"results_dir={results}", cwd=tmp_path)
    assert budget.returncode == 2 and budget.stderr.strip().startswith("error: budget=-5"), budget.stderr
    golden = ipp("golden", cwd=tmp_path)  # argparse: --check or --write required
    assert golden.returncode == 2 and "one of the arguments --write --check is required" in golden.stderr
    assert not results.exists()


PLUGIN = '''"""A test plug-in: the random baseline under another name, and a planner that breaks the protocol."""
from dataclasses import dataclass

from ipp.planners import RandomPlanner


@dataclass
class Mine(RandomPlanner):
    name: str = "mine"


@dataclass
class Broken(RandomPlanner):
    name: str = "broken"

    def plan(self, world, gmap, start, elapsed, remaining, rng):
        raise RuntimeError("broken planner: refuses to plan")
'''


def test_a_plugin_planner_runs_next_to_a_builtin_and_a_failing_one_makes_the_sweep_exit_1(tmp_path):
    folder = tmp_path / "my_plugins"
    (folder / "planner").mkdir(parents=True)
    (folder / "my_planners.py").write_text(PLUGIN)
    for name, cls in (("mine", "Mine"), ("broken", "Broken")):
        (folder / "planner" / f"{name}.yaml").write_text(f"_target_: my_planners.{cls}\nwaypoints: 4\n"
                                                         "max_range: 16.0\n")
    results = tmp_path / "results"
    work = tmp_path / "elsewhere"
    work.mkdir()
    done = ipp("sweep", "--plugins", str(folder), "planner=random,mine,broken", f"results_dir={results}", *TINY,
               cwd=work, env={plugins.ENV: ""})
    assert done.returncode == 1, done.stderr[-3000:]  # the failed trial's status passes through
    planners = {pd.read_parquet(path, columns=["planner"])["planner"].iloc[0]: path
                for path in results.glob("*.parquet")}
    assert set(planners) == {"random", "mine"}
    # same streams, same rule, same library: the plug-in flies the built-in's trial exactly
    mine, builtin = (pd.read_parquet(planners[name], columns=["t", "trace", "x", "y", "z"]) for name in
                     ("mine", "random"))
    pd.testing.assert_frame_equal(mine, builtin, check_exact=True)
    failed = [json.loads(path.read_text()) for path in (results / "_failed").glob("*broken*.json")]
    assert len(failed) == 1 and "broken planner: refuses to plan" in failed[0]["error"]


def test_ipp_plugins_variable_composes_a_plugin_config_for_python_m_ipp_sweep(tmp_path):
    folder = tmp_path / "plug"
    (folder / "planner").mkdir(parents=True)
    (folder / "planner" / "mine.yaml").write_text("_target_: my_planners.Mine\nwaypoints: 4\nmax_range: 12.5\n")
    done = subprocess.run([sys.executable, "-m", "ipp.sweep", "--cfg", "job", "planner=mine"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(ROOT), plugins.ENV: str(folder)})
    assert done.returncode == 0, done.stderr[-2000:]
    assert "planner:\n  _target_: my_planners.Mine\n  waypoints: 4\n  max_range: 12.5\n" in done.stdout
    missing = subprocess.run([sys.executable, "-m", "ipp.sweep", "planner=random"], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120,
                             env={**os.environ, "PYTHONPATH": str(ROOT), plugins.ENV: str(tmp_path / "gone")})
    assert missing.returncode == 2 and missing.stderr.strip().count("\n") == 0, missing.stderr
    assert f"'{tmp_path / 'gone'}' does not exist" in missing.stderr


def test_python_m_ipp_is_the_same_command(tmp_path):
    done = subprocess.run([sys.executable, "-m", "ipp", "--help"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=60, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0 and done.stdout.strip() == cli.usage()


ANALYSIS_CALLS = {"figures": ["{d}", "--out", "{o}"], "claims": ["{d}"], "report": ["{d}", "--out", "{o}"],
                  "view": ["{d}", "--planner", "ipp", "--trial", "0", "--out", "{o}/trial.html"],
                  "ablation": ["table", "{d}", "--out", "{o}/ablation.md"], "beyond": ["fleet", "{d}"],
                  "dispatch": ["{d}", "{d}"]}


@pytest.mark.parametrize("name", list(ANALYSIS_CALLS))
def test_analysis_commands_pass_bad_input_through_as_2_from_any_folder(name, tmp_path):
    """A well-formed call on a results folder that does not exist: one line naming it, exit 2, nothing written."""
    missing = tmp_path / "no_results"
    arguments = [a.format(d=missing, o=tmp_path / "out") for a in ANALYSIS_CALLS[name]]
    done = ipp(name, *arguments, cwd=tmp_path)
    assert done.returncode == 2 and done.stderr.count("\n") == 1, (done.returncode, done.stderr[-1000:])
    assert done.stderr.startswith("error: ") and str(missing) in done.stderr
    assert not list(tmp_path.iterdir())
