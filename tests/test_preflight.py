"""Pre-flight (issue 12, item 7): every setting is either rejected before any trial runs, or it works.

Every numeric (or null) setting of every option of every config group (scene, field, prior, sensor,
planner: the options are the files of ``ipp/conf/<group>/``, their keys the leaves of the composed
config) and every top-level one (budget, trials, trial, seed, n_jobs, cache_dir, trajectory.*,
library.*, list elements included) is given a string, a negative, 0, nan and inf. Enumerated from the
configs themselves, so a key or an option added later is covered without touching this file.

Each case must end one of two ways:

- **rejected**: :func:`ipp.preflight.preflight` raises :class:`~ipp.preflight.InputError` whose message is
  one line naming the key (``iterations=`` or ``planner.iterations=``) with the bad value and what was
  expected; the command then prints it as the single line ``error: ...`` and exits 2 (the end-to-end
  check of that step is the bad-input catalogue of tests/test_reliability.py, run as real processes).
- **accepted**: then a trial with that setting runs: :func:`ipp.sweep.run_trial` builds the scene, field,
  prior, world and planner, flies a mission (5 s budget: one replan, one image) and writes a complete
  trial, returning ``"ok"``. "Accepted" guarantees that the setting does not fail a trial.

Cases are checked in-process on the composed config (one composition per option; each case applies its
override as Hydra does: the override parser's value, ``OmegaConf.update``), so the ~300 cases stay cheap;
the scenes and fields built are shared across cases (``preflight(config, built=...)``).
"""

from __future__ import annotations

import copy
import re
from importlib import resources
from pathlib import Path

import pandas as pd
import pytest
import trimesh
from hydra import compose, initialize_config_module
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import ConfigCompositionException
from omegaconf import DictConfig, ListConfig, OmegaConf, open_dict
from omegaconf.errors import ValidationError
from threadpoolctl import threadpool_limits

from ipp.preflight import InputError, _describe, _job_overrides, preflight

VALUES = ("abc", "-1", "0", "nan", "inf")  # a string, a negative, zero, nan, inf
GROUPS = ("scene", "field", "prior", "sensor", "planner")
SMALL = ("trials=1", "budget=5")  # one trial, one replan: what an accepted case must survive
COARSE = {"scene=cylinder": ("scene.facets=400",),  # the meshes the cases start from, coarse: a case's own
          "scene=airliner": ("scene.facets=1000",)}  # scene.facets override comes after and wins
CHEAP = {"planner": ("planner=random",), "planner=ipp": ("planner.iterations=2",)}  # planning is not the point
NEEDS = {  # options with a mandatory file: where the test finds one (INPUTS is the folder made below)
    "scene=file": ("scene.path={INPUTS}/part.stl",),
    "field=csv": ("scene=file", "scene.path={INPUTS}/part.stl", "field.path={INPUTS}/part.csv"),
}
INPUTS = Path("/nonexistent")  # at collection; the cases run with the `inputs` fixture's folder


def options() -> list[str]:
    """Every ``group=option`` of ipp/conf, from its files."""
    conf = resources.files("ipp.conf")
    return [f"{group}={entry.name.removesuffix('.yaml')}" for group in GROUPS
            for entry in sorted(conf.joinpath(group).iterdir(), key=lambda e: e.name) if entry.name.endswith(".yaml")]


def base_overrides(option: str | None, inputs: Path) -> list[str]:
    """The option's config as the cases start from it: a coarse tank unless a scene is the option, the
    random planner unless a planner is, a short CMA-ES for the ipp planner."""
    extra = [] if option is None else [option, *NEEDS.get(option, ())]
    scene = next((o for o in extra if o.startswith("scene=")), "scene=cylinder")
    planner = CHEAP.get(option, ()) if str(option).startswith("planner=") else CHEAP["planner"]
    return [*SMALL, *COARSE.get(scene, ()), *planner, *(o.format(INPUTS=inputs) for o in extra)]


def _numeric_or_null(value) -> bool:
    return value is None or (isinstance(value, (int, float)) and not isinstance(value, bool))


def keys(cfg: DictConfig, option: str | None) -> list[str]:
    """The numeric or null settings of ``option``'s group node, or (``option`` None) the top level's."""
    if option is not None:
        group = option.split("=")[0]
        return [f"{group}.{key}" for key, value in cfg[group].items()
                if key != "_target_" and _numeric_or_null(value)]
    found = []
    for key, value in cfg.items():
        if key in (*GROUPS, "hydra"):
            continue
        for leaf, item in (value.items() if isinstance(value, DictConfig) else [(None, value)]):
            name = key if leaf is None else f"{key}.{leaf}"
            items = enumerate(item) if isinstance(item, ListConfig) else [(None, item)]
            found += [name if index is None else f"{name}.{index}" for index, element in items
                      if _numeric_or_null(element)]
    return found


def _compose(overrides: list[str]) -> DictConfig:
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose("config", overrides, return_hydra_config=True)


def _cases() -> list[tuple[str | None, str, str]]:
    """(option or None for the top level, key, value); composing needs no file, so INPUTS need not exist."""
    return [(option, key, value) for option in [*options(), None]
            for key in keys(_compose(base_overrides(option, INPUTS)), option) for value in VALUES]


CASES = _cases()


def _id(case) -> str:
    option, key, value = case
    return f"{option or 'settings'}:{key}={value}"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """A small part (metres) and its field, for scene=file and field=csv."""
    folder = tmp_path_factory.mktemp("inputs")
    part = trimesh.creation.box((6.0, 4.0, 5.0))
    part.apply_translation([0, 0, 2.5])
    part = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=1.8))
    part.export(folder / "part.stl")
    nodes, _ = trimesh.remesh.subdivide_to_size(part.vertices, part.faces, max_edge=0.5)
    pd.DataFrame({"x": nodes[:, 0], "y": nodes[:, 1], "z": nodes[:, 2], "value": 20 + nodes[:, 2]}).to_csv(
        folder / "part.csv", index=False)
    return folder


@pytest.fixture(scope="module")
def workspace(tmp_path_factory, inputs):
    """Per option: the composed config (results and cache in tmp folders); the built scenes and fields,
    shared by every case."""
    root = tmp_path_factory.mktemp("preflight")
    composed = {}
    for option in [*options(), None]:
        cfg = _compose([*base_overrides(option, inputs), f"results_dir={root / 'results'}",
                        f"cache_dir={root / 'cache'}"])
        composed[option] = cfg
    return {"composed": composed, "built": {}, "root": root}


def _with_override(cfg: DictConfig, override: str) -> DictConfig:
    """``cfg`` with one more command-line override, applied as Hydra applies it. A value the typed schema
    rejects fails there, as Hydra's composition of the command line does (``Error merging override ...``,
    OmegaConf's ValidationError its cause): InputError with the command's one line (``ipp.sweep.main``)."""
    (parsed,) = OverridesParser.create().parse_overrides([override])
    cfg = copy.deepcopy(cfg)
    try:
        OmegaConf.update(cfg, parsed.key_or_group, parsed.value(), merge=True)
    except ValidationError as error:
        composing = ConfigCompositionException(f"Error merging override {override}")
        composing.__cause__ = error
        raise InputError(_describe(composing)) from error
    with open_dict(cfg.hydra):
        cfg.hydra.overrides.task.append(override)
    return cfg


def _names_the_key(message: str, key: str, value: str) -> bool:
    """``message`` names the setting (its last name, or a list's name for an element) with the value."""
    leaf = [part for part in key.split(".") if not part.isdigit()][-1]
    return bool(re.search(rf"\b{re.escape(leaf)}(\.\d+)?=.*{re.escape(value)}", message))  # band.1='abc' too


RUN_EVERY = 3  # CI time: every 3rd accepted case runs its trial by default, the others in the slow set
SLOW_OPTIONS = ("scene=airliner",)  # its cases build the airliner (uncached with scene.cache=0): the slow set


def _marked(case) -> pytest.param:
    return pytest.param(case, id=_id(case), marks=pytest.mark.slow if case[0] in SLOW_OPTIONS else ())


@pytest.mark.parametrize("case", [_marked(case) for case in CASES])
def test_every_setting_is_rejected_in_one_line_or_a_trial_runs_with_it(case, workspace, monkeypatch):
    _rejected_or_runs(case, workspace, monkeypatch, run=CASES.index(case) % RUN_EVERY == 0)


@pytest.mark.slow
@pytest.mark.parametrize("case", [case for i, case in enumerate(CASES) if i % RUN_EVERY], ids=_id)
def test_every_accepted_setting_runs_a_trial(case, workspace, monkeypatch):
    _rejected_or_runs(case, workspace, monkeypatch, run=True)


def _rejected_or_runs(case, workspace, monkeypatch, run: bool) -> None:
    """``case`` is rejected by pre-flight in one line naming the key, or accepted and (``run``) a trial runs."""
    from ipp import provenance, sweep

    option, key, value = case
    results = workspace["root"] / "runs" / f"{'trial' if run else 'check'}-{_id(case)}".replace("/", "_")
    results.mkdir(parents=True)
    monkeypatch.chdir(results)  # a relative folder (cache_dir=abc) lands there, not in the repository
    try:
        preflight(_with_override(workspace["composed"][option], f"{key}={value}"), built=workspace["built"])
    except InputError as error:
        message = str(error)
        assert "\n" not in message and message.strip() == message, message
        assert _names_the_key(message, key, value), f"{message!r} does not name {key}={value}"
        assert "expected" in message, message
        return
    if not run:
        return
    # accepted: a trial with it must run
    cfg = _with_override(workspace["composed"][option], f"{key}={value}")
    monkeypatch.setattr(provenance, "git_sha", lambda: "test")  # no git process per case
    with open_dict(cfg):
        cfg.results_dir = str(results)
        del cfg["hydra"]  # as a job sees it
    with threadpool_limits(limits=1):  # as the sweep's jobs run
        outcome = sweep.run_trial(cfg)
    status = outcome if isinstance(outcome, str) else outcome.status  # an Outcome (status, fallbacks)
    failures = list((results / "_failed").glob("*.json"))
    assert status == "ok", f"accepted {key}={value} but the trial failed: {failures[0].read_text()[:3000]}"
    assert len(list(results.glob("*.parquet"))) == 1


def test_the_enumeration_covers_every_group_and_the_issue_cases():
    """The cases the issue names, and every group and option, are in the catalogue (a broken enumeration
    would make the test above vacuous)."""
    ids = {_id(case) for case in CASES}
    assert {"sensor=camera:sensor.noise_a=0", "prior=spd:prior.dof=0", "planner=ipp:planner.iterations=abc",
            "settings:budget=nan", "settings:library.band.1=inf", "settings:trajectory.v_max=-1"} <= ids
    assert {option for option, _, _ in CASES} == {*options(), None}
    assert len(options()) >= 13  # 3 scenes, 2 fields, 4 priors, 1 sensor, 3 planners
    assert len(CASES) == len(VALUES) * len({(option, key) for option, key, _ in CASES}) > 250


@pytest.mark.parametrize("override, message", [
    ("planner.iterations=abc", "planner.iterations='abc', expected an integer"),
    ("sensor.noise_a=0", "Camera: noise_a=0.0, expected a positive finite number"),
    ("prior.dof=0", "spd: dof=0, expected a positive integer"),
    ("planner.population=0", "ipp planner: population=0, expected null or at least 2"),
    ("trial=-1", "trial=-1, expected a non-negative integer"),
    ("cache_dir=0", "cache_dir=0, expected a folder or null (the default cache)"),
])
def test_the_issue_cases_say_which_key_and_what_was_expected(override, message, workspace):
    option = {"prior": "prior=spd", "planner": "planner=ipp"}.get(override.split(".")[0])
    with pytest.raises(InputError) as caught:
        preflight(_with_override(workspace["composed"][option], override), built=workspace["built"])
    assert str(caught.value) == message


@pytest.mark.parametrize("overrides", [
    ["trials=2"], ["experiment=smoke"], ["planner=ipp,random", "budget=10,20", "trials=3"],
    ["prior=mgp,identity", "trial=5"], ["planner=choice(ipp,coverage)", "seed=range(0,4,2)"],
])
def test_the_jobs_are_those_hydras_basic_sweeper_launches(overrides):
    """Our expansion of the sweep (public override parser) against the basic sweeper's own (a private
    Hydra function, used here only as the reference): the same jobs in the same order."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        cfg = GlobalHydra.instance().config_loader().load_configuration("config", overrides, RunMode.MULTIRUN)
    params = [f"{key}={value}" for key, value in cfg.hydra.sweeper.params.items()]
    parsed = OverridesParser.create().parse_overrides(params + list(cfg.hydra.overrides.task))
    reference = [job for batch in BasicSweeper.split_arguments(parsed, None) for job in batch]
    assert len(reference) > 1 and _job_overrides(cfg) == reference


def test_the_hydra_api_the_sweep_relies_on_is_there():
    """ipp.sweep.main and ipp.preflight use Hydra's plugin-facing API (hydra.core, not hydra._internal):
    the config loader of GlobalHydra and the override parser. Fails loudly if an upgrade changes it."""
    import inspect

    from hydra.core.config_loader import ConfigLoader
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.types import Override

    assert {"config_name", "overrides", "run_mode", "validate_sweep_overrides"} <= set(
        inspect.signature(ConfigLoader.load_configuration).parameters)
    assert list(inspect.signature(ConfigLoader.load_sweep_config).parameters)[1:] == ["master_config",
                                                                                      "sweep_overrides"]
    assert callable(GlobalHydra.instance().config_loader)
    for method in ("is_sweep_override", "is_discrete_sweep", "sweep_string_iterator", "get_key_element",
                   "get_value_element_as_str", "value"):
        assert callable(getattr(Override, method)), method
