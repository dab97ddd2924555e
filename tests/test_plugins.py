"""ipp.plugins: plug-in folders on sys.path (here and in worker processes), on Hydra's search path, validated, and
their code versions. References: Hydra's own override parser and config loader, a fresh Python process."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_module
from hydra.core.override_parser.overrides_parser import OverridesParser

from ipp import plugins

ROOT = Path(__file__).resolve().parents[1]
PLANNER_YAML = "_target_: mine.MinePlanner\nwaypoints: 3\n"


def plugin_folder(base: Path, name: str = "plug") -> Path:
    folder = base / name
    (folder / "planner").mkdir(parents=True)
    (folder / "planner" / "mine.yaml").write_text(PLANNER_YAML)
    (folder / "mine.py").write_text("class MinePlanner:\n    def __init__(self, waypoints: int = 4):\n"
                                    "        self.waypoints = waypoints\n")
    return folder


@pytest.fixture
def clean_path():
    """Restore sys.path after a test that activates folders."""
    saved = list(sys.path)
    yield
    sys.path[:] = saved


def test_activate_from_env_puts_each_folder_on_sys_path_once_and_normalises_the_variable(tmp_path, clean_path):
    a, b = plugin_folder(tmp_path, "a"), plugin_folder(tmp_path, "b")
    env = {plugins.ENV: os.pathsep.join([str(a), "", str(b / ".." / "b"), str(a)])}
    first = plugins.activate_from_env(env)
    second = plugins.activate_from_env(env)
    assert first == second == [a.resolve(), b.resolve()]
    assert sys.path.count(str(a.resolve())) == 1 and sys.path.count(str(b.resolve())) == 1
    assert env[plugins.ENV] == os.pathsep.join([str(a.resolve()), str(b.resolve())])
    # after the installed packages: a plug-in never shadows ipp or a dependency
    assert sys.path.index(str(a.resolve())) > max(i for i, p in enumerate(sys.path) if "site-packages" in p)


def test_no_variable_activates_nothing(clean_path):
    before = list(sys.path)
    assert plugins.activate_from_env({}) == [] and plugins.activate_from_env({plugins.ENV: " "}) == []
    assert sys.path == before


@pytest.mark.parametrize("kind", ["missing", "file"])
def test_a_missing_folder_or_a_file_is_a_one_line_error_naming_it(tmp_path, kind, clean_path):
    bad = tmp_path / "nope"
    if kind == "file":
        bad.write_text("")
    before = list(sys.path)
    env = {plugins.ENV: os.pathsep.join([str(plugin_folder(tmp_path)), str(bad)])}
    with pytest.raises(plugins.PluginError) as error:
        plugins.activate_from_env(env)
    message = str(error.value)
    assert "\n" not in message and str(bad) in message and plugins.ENV in message
    assert ("does not exist" if kind == "missing" else "is a file") in message
    assert sys.path == before  # nothing activated when one folder is bad


def test_activate_merges_new_folders_into_the_environment(tmp_path, clean_path):
    a, b = plugin_folder(tmp_path, "a"), plugin_folder(tmp_path, "b")
    env = {plugins.ENV: str(a)}
    assert plugins.activate([b, a], origin="--plugins", environ=env) == [a.resolve(), b.resolve()]
    assert env[plugins.ENV] == os.pathsep.join([str(a.resolve()), str(b.resolve())])
    with pytest.raises(plugins.PluginError, match="^--plugins: plug-in folder 'x/y' does not exist"):
        plugins.activate(["x/y"], origin="--plugins", environ={})


def _searchpath(overrides):
    """The hydra.searchpath list of ``overrides`` as Hydra's own parser reads it."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    lists = [o.value() for o in parsed if o.key_or_group == plugins.SEARCHPATH_KEY]
    assert len(lists) == 1, overrides
    return lists[0]


def test_with_searchpath_is_read_back_by_hydras_parser_even_for_awkward_paths(tmp_path):
    awkward = tmp_path / "my plug-ins, v2 = 'new'"
    overrides = plugins.with_searchpath(["planner=ipp,mine", "trials=2"], [tmp_path, awkward])
    assert overrides[:2] == ["planner=ipp,mine", "trials=2"]
    assert _searchpath(overrides) == [f"file://{tmp_path.as_posix()}", f"file://{awkward.as_posix()}"]


def test_with_searchpath_is_idempotent_and_keeps_a_users_own_entries(tmp_path):
    once = plugins.with_searchpath(["trials=1"], [tmp_path])
    assert plugins.with_searchpath(once, [tmp_path]) == once
    assert plugins.with_searchpath(["trials=1"], []) == ["trials=1"]
    mixed = plugins.with_searchpath(["hydra.searchpath=[pkg://other.conf]"], [tmp_path])
    assert _searchpath(mixed) == ["pkg://other.conf", f"file://{tmp_path.as_posix()}"]
    with pytest.raises(plugins.PluginError, match="expected hydra.searchpath=\\[...\\]"):
        plugins.with_searchpath(["hydra.searchpath=pkg://x"], [tmp_path])


def test_a_plugin_config_composes_next_to_the_built_in_planners(tmp_path, clean_path):
    folder = plugin_folder(tmp_path)
    overrides = plugins.with_searchpath(["planner=mine"], [folder])
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        mine = compose("config", overrides=overrides)
        builtin = compose("config", overrides=plugins.with_searchpath(["planner=random"], [folder]))
    assert mine.planner._target_ == "mine.MinePlanner" and mine.planner.waypoints == 3
    assert builtin.planner._target_ == "ipp.planners.RandomPlanner"


def test_a_worker_process_imports_the_plugin_after_activate_from_env(tmp_path):
    folder = plugin_folder(tmp_path)
    (folder / "colorsys.py").write_text("SHADOW = True\n")  # a stdlib name: must not shadow the real one
    code = ("from ipp.plugins import activate_from_env; activate_from_env(); import mine, colorsys; "
            "print(mine.MinePlanner().waypoints, hasattr(colorsys, 'SHADOW'))")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=60,
                          env={**os.environ, plugins.ENV: str(folder), "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["4", "False"]


def test_code_versions_follow_the_plugins_sources_not_their_location(tmp_path):
    a, b = plugin_folder(tmp_path, "a"), plugin_folder(tmp_path, "b")
    (a / "__pycache__").mkdir()
    (a / "__pycache__" / "mine.cpython-311.pyc").write_bytes(b"\x00")
    (a / "notes.txt").write_text("not code")
    versions = plugins.code_versions({plugins.ENV: os.pathsep.join([str(a), str(b)])})
    assert list(versions) == [str(a.resolve()), str(b.resolve())]
    assert versions[str(a.resolve())] == versions[str(b.resolve())]
    (b / "mine.py").write_text((b / "mine.py").read_text() + "# an edit\n")
    (a / "planner" / "mine.yaml").write_text(PLANNER_YAML + "# an edit\n")
    edited = plugins.code_versions({plugins.ENV: os.pathsep.join([str(a), str(b)])})
    assert all(edited[key] != versions[key] for key in versions)
    assert plugins.code_versions({}) == {}
