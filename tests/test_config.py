"""The typed config (issue 25, item 3): every key typed by a schema, type and range errors in one line naming the
key, per-planner settings with one name each (``planners.NAME.KEY``, ``planners.all.KEY``), the old
``options.*`` names as aliases with the same config hash, plug-in settings typed from their target's signature,
random streams passed by the builder protocol (``rng``), and a note for folders recorded before the hashes changed.
"""

from __future__ import annotations

import dataclasses
import functools
import subprocess
import sys
import typing
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hydra import compose, initialize_config_module
from omegaconf import DictConfig, OmegaConf

from ipp import records, registry, schema
from ipp.config import ALIASES, aliases, config_hash, effective, recorded_config
from ipp.preflight import InputError, preflight

UNTYPED = {"cache_dir", "records.frames", "fleet.starts"}
"""Top-level keys the schema leaves Any on purpose (ipp.preflight, ipp.frames, ipp.fleet check them): a number
given as cache_dir would otherwise be cast to a folder name, frames is "all" or an int, starts a list of poses."""


@functools.cache
def _composed(overrides: tuple[str, ...], hydra: bool = False) -> DictConfig:
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose("config", list(overrides), return_hydra_config=hydra)


def composed(*overrides: str, hydra: bool = False) -> DictConfig:
    return _composed(tuple(overrides), hydra).copy()


def _bad_input(overrides: list[str], capsys) -> str:
    """The command line's one line on stderr (``ipp.sweep._compose_or_abort``, as ``main`` runs it), exit 2."""
    from ipp.sweep import _compose_or_abort

    with pytest.raises(SystemExit) as stopped:
        _compose_or_abort(overrides, False)
    assert stopped.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_every_key_of_the_composed_config_is_typed_by_the_schema():
    cfg = composed()
    hints = typing.get_type_hints(schema.Settings)
    for key in cfg:
        if key in ("hydra", *schema.REGISTRIES.values()) or key in ("scene", "field", "prior", "map", "sensor",
                                                                     "planner"):
            continue
        assert key in hints, f"{key}: not in ipp.schema.Settings"
        if dataclasses.is_dataclass(hints[key]):
            node_hints = typing.get_type_hints(hints[key])
            for leaf in cfg[key]:
                assert leaf in node_hints, f"{key}.{leaf}: not in ipp.schema.{hints[key].__name__}"
                assert node_hints[leaf] is not typing.Any or f"{key}.{leaf}" in UNTYPED, f"{key}.{leaf}: untyped"
        else:
            assert hints[key] is not typing.Any or key in UNTYPED, f"{key}: untyped"
    assert set(schema.NODES) == {k for k, h in hints.items() if dataclasses.is_dataclass(h)}


def test_the_schemas_defaults_are_config_yamls_values():
    """One source of truth: the schema's defaults equal the values config.yaml (and the default library) set."""
    cfg = composed("~protocol")
    typed = OmegaConf.structured(schema.Settings)
    for key in (*schema.NODES, "experiment_name", "trials", "trial", "seed", "budget", "results_dir", "cache_dir",
                "n_jobs", "rerun_stale"):
        assert OmegaConf.to_container(cfg[key]) == OmegaConf.to_container(typed[key]) if isinstance(
            cfg[key], DictConfig) else cfg[key] == typed[key], key


@pytest.mark.parametrize(("overrides", "line"), [
    (["budget=abc"], "error: budget='abc', expected a positive flight time in s"),  # the field's declared text
    (["trajectory.coefficients=1.5"], "error: trajectory.coefficients=1.5, expected an integer"),
    (["trajectory.enforce_limits=maybe"], "error: trajectory.enforce_limits='maybe', expected true or false"),
    (["fleet.size=two"], "error: fleet.size='two', expected a positive number of UAVs"),
    (["planner=random", "planners.ipp.iterations=many"], "error: planners.ipp.iterations='many', expected an integer"),
    (["planners.all.max_range=far"], "error: planners.all.max_range='far', expected a finite number"),
    (["planner=random", "planners.ipp.reach=3"], "error: planners.ipp.reach: no such setting of planner option 'ipp', "
     "expected one of waypoints, max_range, iterations, sigma, population, optimize_yaw, collision_weight, optimize, "
     "greedy_time, revisit_current, flown, objective_period_floor, objective_collision, objective_max_images, "
     "objective_outside_box, objective_past_budget, objective_gain_facets, name, report"),
    (["planners.mine.k=1"], "error: planners.mine.k: no planner option 'mine', expected planners.NAME.KEY with NAME "
     "one of all, coverage, ipp, mcts, random"),
    (["planners.global.anneal_steps=5"], "error: planners.global.anneal_steps: planner option 'global' is named by a "
     "Python keyword and has no planners.global entry, expected planner.anneal_steps with planner=global"),
    (["priors.spd.methd=authors"], "error: priors.spd.methd: no such setting of prior option 'spd', expected one of "
     "trace, dof, method, variance, lengthscale, mean, cache, geodesic_method"),
])
def test_type_errors_come_from_the_schema_in_one_line(overrides, line, capsys):
    """OmegaConf's own message spans lines (full_key, object_type ...); the command prints one, naming the key,
    also for a planner that is not in the sweep (planner=random, planners.ipp.*)."""
    assert _bad_input(overrides, capsys) == line


@pytest.mark.parametrize(("override", "message"), [
    ("budget=-5", "budget=-5.0, expected a positive flight time in s"),
    ("budget=nan", "budget=nan, expected a positive flight time in s"),
    ("mission.clock=hourly", "mission.clock='hourly', expected one of continuous, per_trajectory"),
    ("metrics.trace=some", "metrics.trace='some', expected one of mapped, all"),
    ("library.n_yaws=0", "library.n_yaws=0, expected a positive integer"),
    ("library.band=[3.0,inf]", "library.band=[3.0, inf], expected [near, far] in m with 0 <= near < far"),
    ("fleet.retries=-1", "fleet.retries=-1, expected a non-negative integer"),
    ("trajectory.v_max=0", "trajectory.v_max=0.0, expected a positive speed in m/s"),
    ("records.frames_mb=inf", "records.frames_mb=inf, expected a positive finite number of MB"),
    ("prior.learn_every=0", "prior.learn_every=0, expected a positive integer"),
    ("field.fixed=1", "field.fixed=1, expected true or false"),
])
def test_range_errors_come_from_the_schema_in_one_line(override, message):
    key, _, value = override.partition("=")
    cfg = composed()
    OmegaConf.update(cfg, key, OmegaConf.create({"v": _parsed(value)})["v"], merge=True)
    with pytest.raises(ValueError) as caught:
        schema.check(cfg)
    assert str(caught.value) == message


def _parsed(value: str):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    return OverridesParser.create().parse_overrides([f"k={value}"])[0].value()


def test_preflight_reports_a_range_error_as_input_error(tmp_path):
    cfg = composed("mission.clock=hourly", f"results_dir={tmp_path}", "trials=1", hydra=True)
    with pytest.raises(InputError, match=r"^mission.clock='hourly', expected one of continuous, per_trajectory$"):
        preflight(cfg)


@pytest.mark.parametrize(("old", "planners"), [
    ("options.max_range=12", ("ipp", "random")), ("options.greedy_time=authors", ("ipp",)),
    ("options.viewpoints=cover", ("coverage",)), ("options.spd_method=authors", ()),
])
def test_old_option_names_are_aliases_with_the_same_config_hash(old, planners):
    renamed, notes = aliases([old, "planner=ipp"])
    key = old.partition("=")[0]
    assert renamed == [f"{ALIASES[key]}={old.partition('=')[2]}", "planner=ipp"]
    assert notes == [f"{key} is deprecated: it is {ALIASES[key]} (same setting, same config hash)"]
    for planner in ("ipp", "coverage", "random"):
        prior = "prior=spd" if key == "options.spd_method" else "prior=mgp"
        new = config_hash(composed(f"planner={planner}", prior, *aliases([old])[0]))
        assert new == config_hash(composed(f"planner={planner}", prior, f"{ALIASES[key]}={old.partition('=')[2]}"))
        changed = new != config_hash(composed(f"planner={planner}", prior))
        assert changed == (planner in planners or key == "options.spd_method"), (planner, old)


def test_the_command_line_renames_an_old_name_with_a_one_line_note(tmp_path):
    done = subprocess.run([sys.executable, "-m", "ipp.sweep", "options.max_range=12", "budget=-1",
                           f"results_dir={tmp_path / 'r'}"], capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.splitlines() == [
        "[ipp] note: options.max_range is deprecated: it is planners.all.max_range (same setting, same config hash)",
        "error: budget=-1.0, expected a positive flight time in s"]
    assert not (tmp_path / "r").exists()


def test_a_trial_applies_only_its_own_planners_entry_and_records_no_registry():
    both = ("planners.all.max_range=12", "planners.ipp.max_range=10", "planners.coverage.viewpoints=ring")
    ipp, rnd, cov = (effective(composed(f"planner={p}", *both)).planner for p in ("ipp", "random", "coverage"))
    assert (ipp.max_range, rnd.max_range, cov.viewpoints) == (10.0, 12.0, "ring")  # NAME wins over all
    assert "max_range" not in cov
    for planner in ("ipp", "random"):  # another planner's entry leaves the trial (and its hash) equal
        assert config_hash(composed(f"planner={planner}", "planners.coverage.viewpoints=ring")) == config_hash(
            composed(f"planner={planner}"))
    recorded = recorded_config(composed("planner=ipp", *both))
    assert not {"planners", "priors", "options"} & set(recorded) and recorded["planner"]["max_range"] == 10.0


def test_a_planner_setting_on_the_command_line_wins_over_the_registry(tmp_path):
    """``planner.max_range=9`` is that one planner's own setting: it beats the protocol's planners.all.max_range."""
    cfg = composed("planner=ipp", "planner.max_range=9", f"results_dir={tmp_path}", hydra=True)
    assert effective(cfg).planner.max_range == 9.0
    assert recorded_config(cfg)["planner"]["max_range"] == 9.0
    assert config_hash(cfg) == config_hash(composed("planner=ipp", "planners.ipp.max_range=9"))


MINE = '''
from ipp.planners import RandomPlanner


class Mine(RandomPlanner):
    """A plug-in: the random planner with its own annotated settings."""

    def __init__(self, reach: float = 16.0, tries: int = 3, waypoints: int = 4):
        super().__init__(waypoints=waypoints, max_range=reach)
        self.tries = tries
'''


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    folder = tmp_path / "plugins"
    (folder / "planner").mkdir(parents=True)
    (folder / "cfg_test_mine.py").write_text(MINE)
    (folder / "planner" / "mine.yaml").write_text("_target_: cfg_test_mine.Mine\nreach: 16.0\ntries: 3\n")
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("IPP_PLUGINS", str(folder))  # as `ipp sweep --plugins` sets it
    registry.register([folder])
    yield folder
    registry.register([])


def test_a_plugins_settings_are_typed_from_its_signature_without_schema_code(plugin, capsys):
    path = f"hydra.searchpath=[file://{plugin}]"
    assert _bad_input([path, "planners.mine.tries=abc"], capsys) == (
        "error: planners.mine.tries='abc', expected an integer")
    assert _bad_input([path, "planners.mine.speed=1"], capsys).startswith(
        "error: planners.mine.speed: no such setting of planner option 'mine', expected one of reach, tries")
    cfg = composed(path, "planner=mine", "planners.mine.reach=9", "planners.all.max_range=12")
    assert OmegaConf.to_container(effective(cfg).planner) == {"_target_": "cfg_test_mine.Mine", "reach": 9.0,
                                                              "tries": 3}  # no max_range: Mine has none
    typed = schema.target_schema("cfg_test_mine.Mine")
    with pytest.raises(ValueError, match=r"^planner.tries='abc', expected an integer$"):
        schema.check_node(OmegaConf.create({"tries": "abc"}), typed, "planner.")
    with pytest.raises(ValueError, match=r"^planner.reach=nan, expected a finite number$"):
        schema.check_node(OmegaConf.create({"reach": float("nan")}), typed, "planner.")


def test_random_streams_reach_their_targets_by_the_builder_protocol():
    """A target that declares ``rng`` gets the trial's stream there (the same draw as before issue 25, when
    ``seed: null`` in the yaml was filled by name); one that does not, gets none."""
    from ipp.config import component
    from ipp.fields import heat
    from ipp.scenes import cylinder_tank
    from ipp.trial import build, takes_rng, trial_streams

    assert takes_rng("ipp.fields.heat") and takes_rng("ipp.priors.spd") and not takes_rng("ipp.priors.mgp")
    for group in ("field", "prior"):
        for option in ("heat", "gp", "thermal", "csv") if group == "field" else ("mgp", "spd", "identity"):
            node = composed(f"{group}={option}")[group]
            assert "seed" not in node and "rng" not in node, (group, option)  # no stream keys in the yaml
    scene = cylinder_tank(facets=400)
    cfg = composed("scene.facets=400")
    built = build(component(cfg, "field"), trial_streams(0, 3)["field"], scene=scene)
    np.testing.assert_array_equal(built, heat(scene, trial_streams(0, 3)["field"]))
    assert not np.array_equal(built, heat(scene, trial_streams(0, 4)["field"]))


def test_folders_recorded_before_the_hash_change_get_a_note(tmp_path):
    from ipp.progress import OLDER_NOTE, older_schema_trials

    table = pd.DataFrame({"t": [0.0]})
    records.write_table(tmp_path / "old.parquet", table, {"config_hash": "x"})
    records.write_table(tmp_path / "new.parquet", table, {"config_hash": "y", "config_schema": 2})
    assert older_schema_trials(tmp_path) == 1 and older_schema_trials(tmp_path / "none") == 0
    assert "\n" not in OLDER_NOTE.format(n=1)


def test_recorded_trials_carry_the_config_schema(tmp_path):
    from ipp.config import CONFIG_SCHEMA
    from ipp.trial import run_trial

    cfg = composed("planner=random", "scene.facets=400", "budget=5", f"results_dir={tmp_path}",
                   f"cache_dir={tmp_path / 'cache'}")
    assert run_trial(cfg).status == "ok"
    (path,) = Path(tmp_path).glob("*.parquet")
    meta = records.read_metadata(path)
    assert meta["config_schema"] == CONFIG_SCHEMA and "planners" not in meta["config"]
    assert meta["config_hash"] == config_hash(cfg)


VALUES = ("abc", "-1", "0", "nan", "inf")  # the pre-flight catalogue's values (tests/test_preflight.py)


def _verdict(cfg: DictConfig, override: str, built: dict) -> str:
    """Pre-flight's verdict on ``cfg`` plus one override applied as Hydra applies it: "ok" or the one-line error
    (a type error of the typed registry arises while composing, as on the command line)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import ConfigCompositionException
    from omegaconf import open_dict
    from omegaconf.errors import ValidationError

    from ipp.preflight import _describe

    (parsed,) = OverridesParser.create().parse_overrides([override])
    try:
        OmegaConf.update(cfg, parsed.key_or_group, parsed.value(), merge=True)
    except ValidationError as error:
        composing = ConfigCompositionException(f"Error merging override {override}")
        composing.__cause__ = error
        return _describe(composing)
    with open_dict(cfg.hydra):
        cfg.hydra.overrides.task.append(override)
    try:
        preflight(cfg, built=built)
    except InputError as error:
        return str(error)
    return "ok"


def test_a_planners_registry_key_gets_the_same_preflight_verdict_as_its_own_key(tmp_path):
    """The pre-flight catalogue over the new names: ``planners.ipp.KEY=V`` is rejected (in one line naming KEY,
    as ``planner.KEY``, or its registry name) or accepted exactly when ``planner.KEY=V`` is."""
    base = ("planner=ipp", "scene.facets=400", "trials=1", "budget=5", f"results_dir={tmp_path}",
            f"cache_dir={tmp_path / 'cache'}")
    cfg, built = composed(*base, hydra=True), {}
    keys = [k for k, v in cfg.planner.items() if k != "_target_" and (v is None or type(v) in (int, float))]
    assert {"iterations", "sigma", "max_range", "population"} <= set(keys)
    for key in keys:
        for value in VALUES:
            own = _verdict(composed(*base, hydra=True), f"planner.{key}={value}", built)
            registry = _verdict(composed(*base, hydra=True), f"planners.ipp.{key}={value}", built)
            assert registry.replace("planners.ipp.", "planner.") == own, (key, value, own, registry)
            assert own == "ok" or (f"{key}=" in own and "\n" not in own), own


def test_a_composed_config_unpickles_in_a_fresh_process_with_plain_pickle(plugin, tmp_path):
    """Workers (joblib, submitit, a cluster) unpickle the composed config: its schema classes are found again
    by name (ipp.schema's module __getattr__ registers them, for the worker's IPP_PLUGINS); a plug-in set has
    classes of its own names, so a long-lived worker keeps both sets apart."""
    import pickle

    names = {name for name in registry._DYNAMIC if name.startswith("Config_")}
    assert "Config_builtin" in names and len(names) >= 2
    blob = tmp_path / "cfg.pickle"
    blob.write_bytes(pickle.dumps(composed(f"hydra.searchpath=[file://{plugin}]", "planner=mine",
                                           "planners.mine.tries=7")))
    code = f"import pickle; c = pickle.loads(open({str(blob)!r}, 'rb').read()); print(c.planners.mine.tries)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**__import__("os").environ, "IPP_PLUGINS": str(plugin)})
    assert done.returncode == 0 and done.stdout.strip() == "7", done.stderr[-2000:]
