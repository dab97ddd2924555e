"""Pre-flight: bad input found before any job of a sweep runs, with nothing written.

:func:`preflight` composes every distinct combination of a sweep as Hydra's sweeper will, and builds its
cheap parts (camera, planner, trajectory limits, scene, field; budget, trials, seed; results and cache
folders writable). Bad input raises :class:`InputError` with one line naming the value and what was
expected (``budget=-5.0, expected a positive flight time in s``); :func:`abort` prints it as
``error: ...`` and exits with :data:`EXIT_BAD_INPUT`.
"""

from __future__ import annotations

import inspect
import itertools
import math
import os
import sys
import tempfile
import traceback
import warnings
from pathlib import Path

import numpy as np
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException, InstantiationException, MissingConfigException, OverrideParseException
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import MissingMandatoryValue, OmegaConfBaseException

from ipp import checks, registry, schema
from ipp.cache import cache_dir
from ipp.config import build_scene, component, effective, trial_stem
from ipp.trial import build, mission_settings, takes_rng, trial_streams

EXIT_BAD_INPUT = 2  # bad input found before any job ran; nothing was written


class InputError(ValueError):
    """Bad input found before any trial ran (a setting, a mesh or field file, a folder): the message is one
    line naming the value and what was expected. The command prints ``error: <message>`` and exits with
    :data:`EXIT_BAD_INPUT`, having written nothing."""


def _one_line(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


def _describe(error: BaseException, label: str = "") -> str:
    """One line for the user from a Hydra, OmegaConf or validation error; ``label`` names the config group
    being built, for errors whose message does not say (a ValueError's message always does)."""
    if isinstance(error, MissingConfigException) and error.options and error.missing_cfg_file:
        group, _, name = str(error.missing_cfg_file).rpartition("/")
        return f"{group}={name}, expected one of {', '.join(sorted(error.options))}"
    if isinstance(error, MissingMandatoryValue):
        return _unset(getattr(error, "full_key", None) or label)
    if isinstance(error, InstantiationException) and error.__cause__ is not None:
        error = error.__cause__
    if isinstance(error, ValueError):
        return _one_line(error)
    typed = schema.describe(error)  # a value of the wrong type for the schema
    if typed is not None:
        return typed
    if isinstance(error, OverrideParseException):
        return (f"cannot parse the override {error.override!r}: {_one_line(error.message).split('; See ')[0]}; "
                "expected key=value (https://hydra.cc/docs/advanced/override_grammar/basic)")
    text = _one_line(error)
    if text.startswith("Could not override '"):  # `foo=1`: no such key
        key = text.split("'")[1]
        return registry.unknown_registry_key(key) or (f"{key}: no such setting, expected a key of ipp/conf (to add a "
                                                    f"new key, write +{key}=...)")
    if isinstance(error, OmegaConfBaseException):
        text = text.split("; full_key:")[0]
        label = getattr(error, "full_key", None) or label
    return f"{label}: {text}" if label and label != "settings" else text


HINTS = {"scene.path": "a mesh file (STL/OBJ/PLY)", "field.path": "a CSV file with header x,y,z,value"}


def _unset(key: str) -> str:
    return f"{key} is not set, expected {HINTS.get(key, 'a value')}: add {key}=... to the command"


def abort(error: BaseException, label: str = "") -> None:
    """Report bad input as ``error: ...`` (after the traceback if HYDRA_FULL_ERROR=1) and exit with 2."""
    if os.environ.get("HYDRA_FULL_ERROR") == "1":
        traceback.print_exception(error)
    message = str(error) if isinstance(error, InputError) else _describe(error, label)
    print(f"error: {_one_line(message)}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_BAD_INPUT)  # a BaseException: passes Hydra's callback and error wrappers


def _job_overrides(config: DictConfig, loader=None) -> list[list[str]]:
    """The override list of every job Hydra's basic sweeper will launch (sweeper params, then the command
    line; a later override of a key replaces an earlier one), expanded with the public override parser as
    the basic sweeper does: the Cartesian product of the discrete sweeps, in the order given."""
    params = [f"{key}={value}" for key, value in (config.hydra.sweeper.params or {}).items()]
    parsed = OverridesParser.create(config_loader=loader).parse_overrides(params + list(config.hydra.overrides.task))
    choices: dict[str, list[str]] = {}
    for override in parsed:
        key = override.get_key_element()
        if not override.is_sweep_override():
            choices[key] = [f"{key}={override.get_value_element_as_str()}"]
        elif override.is_discrete_sweep():
            choices[key] = [f"{key}={value}" for value in override.sweep_string_iterator()]
        else:
            raise InputError(f"{override.input_line}, expected values to sweep (a,b,c or range(...) or choice(...)): "
                             "the basic sweeper cannot sweep an interval")
    return [list(job) for job in itertools.product(*choices.values())]


def _check_writable(label: str, folder) -> Path:
    """``folder`` exists as a writable folder or can be created: probe its nearest existing ancestor with a
    file made and deleted at once (nothing is left behind, nothing is created in ``folder``'s place)."""
    path = Path(folder).expanduser().absolute()
    ancestor = path
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        where = "" if ancestor == path else f": {str(ancestor)!r} is a file"
        raise InputError(f"{label}={str(path)!r}{where or ' is a file'}, expected a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=ancestor, prefix=".ipp-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as error:
        raise InputError(f"{label}={str(path)!r}, expected a writable folder ({error.strerror} in "
                         f"{str(ancestor)!r})") from None
    return path


GROUPS = ("scene", "field", "prior", "map", "sensor", "planner")
"""Config groups whose node is typed by its ``_target_``'s signature (:func:`ipp.schema.target_schema`)."""


def _check_types(cfg: DictConfig) -> None:
    """Every setting's type and declared range, before anything is built, so the message names the full key
    and what was expected (``planner.iterations='abc', expected an integer``) rather than the error a component
    would meet using it: the top level's and its nodes' from the schema (:func:`ipp.schema.check`), a group's
    from its ``_target_``'s annotated signature (built-in or plug-in alike). Floats must be finite. Other
    ranges of a group's settings (positive, below 180°) are its component's to check."""
    schema.check(cfg)
    for group in GROUPS:
        node = cfg[group]
        try:
            typed = schema.target_schema(str(node._target_))
        except (ImportError, AttributeError, NameError, TypeError, ValueError) as error:
            raise InputError(f"{group}._target_={node._target_!r}, expected an importable function or class "
                             f"({type(error).__name__}: {_one_line(error)})") from error
        schema.check_node(node, typed, f"{group}.")


def _check_settings(cfg: DictConfig) -> None:
    """Config-level settings of one job that the schema cannot type (OmegaConf would cast a number to a folder
    name; ``n_jobs`` excludes only 0; the band's order; the library kind's scene), and the frames cap."""
    if cfg.cache_dir is not None and not isinstance(cfg.cache_dir, str):
        raise InputError(f"cache_dir={checks.show(cfg.cache_dir)}, expected a folder or null (the default cache)")
    n_jobs = cfg.get("n_jobs", 1)
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, int) or n_jobs == 0:
        raise InputError(f"n_jobs={checks.show(n_jobs)}, expected a positive number of worker processes "
                         "(-1: all CPUs)")
    band = list(cfg.library.band)
    if len(band) != 2 or not 0 <= band[0] < band[1]:
        raise InputError(f"library.band={checks.show(band)}, expected [near, far] in m with 0 <= near < far")
    from ipp.frames import frame_cap

    try:
        frame_cap(cfg.records.frames, cfg.records.frames_mb, 1)  # records.frames / records.frames_mb
    except ValueError as error:
        raise InputError(str(error)) from None


def _check_trajectory(cfg: DictConfig) -> None:
    from ipp.trajectory import EndConstraints, Limits, Trajectory

    t = cfg.trajectory
    limits = Limits(v_max=t.v_max, a_max=t.a_max,
                    yaw_rate_max=math.radians(checks.positive("trajectory.yaw_rate_max_deg", t.yaw_rate_max_deg,
                                                              "°/s")))
    if not isinstance(t.enforce_limits, bool):
        raise InputError(f"trajectory.enforce_limits={checks.show(t.enforce_limits)}, expected true or false")
    Trajectory.through(np.array([[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]]), limits, coefficients=t.coefficients,
                       derivative=t.derivative, rule=t.time_rule, enforce_limits=t.enforce_limits,
                       end_constraints=EndConstraints(**t.end_constraints))


class _SceneTouched(BaseException):  # not an Exception: no `except Exception` in a prior can swallow it
    pass


class _ProbeScene:
    """Stands in for the scene while a prior checks its settings: the first use of the scene (where the
    expensive part, geodesics and the PSD repair, would begin) stops the call."""

    def __getattr__(self, name):
        raise _SceneTouched


def _check_prior(cfg: DictConfig) -> None:
    """The prior's target and settings: it is called on a stand-in scene, which stops it as soon as it
    would start computing, so the settings it validates up front (variance, lengthscale, trace) are checked
    without the cost. Anything it checks later is checked when a trial builds it."""

    build = instantiate(component(cfg, "prior"), _partial_=True)  # without the sweep's own keys (prior.learn*)
    streams = {"rng": None} if takes_rng(str(cfg.prior._target_)) else {}
    inspect.signature(build).bind(scene=None, cache=cfg.cache_dir, **streams)
    try:
        build(scene=_ProbeScene(), cache=cfg.cache_dir, **streams)
    except _SceneTouched:
        pass


def _check_map_size(cfg: DictConfig, scene) -> None:
    """The scene's facets against what the map backend and the prior can hold (one-line errors naming the fix)."""
    from ipp.map.dense import check_dense_size
    from ipp.map.lowrank import check_truncated_size

    if cfg.map.kind == "dense":
        check_dense_size(scene.n_facets)
    else:
        check_truncated_size(str(cfg.prior._target_).rsplit(".", 1)[-1], scene.n_facets)


def _check_job(cfg: DictConfig, built: dict) -> None:
    """Build the cheap parts of one job's configuration; ``built`` memoises scenes, fields and folders."""
    label = "?"
    cfg = effective(cfg)  # the trial's own planner and prior settings applied (planners.*, priors.*)

    def step(name, make):
        nonlocal label
        label = name
        return make()

    for group in ("scene", "field", "prior", "map", "sensor", "planner"):
        for key in cfg[group]:
            if OmegaConf.is_missing(cfg[group], key):
                raise InputError(_unset(f"{group}.{key}"))
    try:
        _check_types(cfg)  # first: the schema's messages name the key and what it expects
        step("settings", lambda: _check_settings(cfg))

        step("settings", lambda: trial_stem(cfg, "0" * 64))  # every part one plain file name (issue 24 item 13)
        step("sensor", lambda: instantiate(cfg.sensor))
        step("trajectory", lambda: _check_trajectory(cfg))
        step("planner", lambda: instantiate(cfg.planner))
        step("map", lambda: instantiate(cfg.map))  # ipp.map.MapSettings checks kind, rank, planning
        if cfg.planner.get("objective_gain_facets") == "authors" and cfg.map.kind != "dense":
            raise InputError(f"planner.objective_gain_facets=authors needs map=dense (the gain over facets other "
                             f"than the mapped ones reads the F×F covariance), got map={cfg.map.kind}")

        step("mission", lambda: mission_settings(cfg))  # mission.clock, mission.yaw, metrics.trace
        for name, folder in (("results_dir", cfg.results_dir), ("cache_dir", cache_dir(cfg.cache_dir))):
            if ("folder", name, str(folder)) not in built:
                built[("folder", name, str(folder))] = step(name, lambda n=name, f=folder: _check_writable(n, f))
        scene_key = (OmegaConf.to_yaml(cfg.scene) + f"margin: {cfg.sensor.max_range}"  # the box grows by the range
                     + f"\nfacet_distance: {cfg.geodesic.facet_distance}")  # a rule of the built scene
        if ("scene", scene_key) not in built:

            built[("scene", scene_key)] = step("scene", lambda: build_scene(cfg))
        scene = built[("scene", scene_key)]
        from ipp.planners.base import require_ring

        if cfg.library.kind == "lattice":
            step("library", lambda: require_ring(scene, "lattice", "library=lattice"))
        if cfg.planner.get("viewpoints") == "ring":
            step("planner", lambda: require_ring(scene, "coverage_lattice", "planner.viewpoints=ring"))
        step("prior", lambda: _check_prior(cfg))
        step("map", lambda: _check_map_size(cfg, scene))  # the dense limit, before any F×F prior is built
        from ipp.fleet import check as check_fleet  # the fleet node and prior.learn* (issue 16)

        step("fleet", lambda: check_fleet(cfg))
        field_key = ("field", scene_key, OmegaConf.to_yaml(cfg.field))
        if field_key not in built:

            stream = trial_streams(cfg.seed, 0)["field"]
            built[field_key] = step("field", lambda: build(component(cfg, "field"), stream, scene=scene))
    except InputError:
        raise
    except (ValueError, TypeError, HydraException, OmegaConfBaseException) as error:
        raise InputError(_describe(error, label)) from error


def preflight(config: DictConfig, built: dict | None = None) -> int:
    """Check every distinct combination of a sweep before any job runs; returns the number of jobs.

    ``config`` is the sweep's master configuration (as the multirun callbacks get it). Each distinct job
    configuration (trial aside) is composed as the sweeper will compose it, so an unknown ``planner=foo`` in
    a sweep list is caught here too, then :func:`_check_job` builds its cheap parts. Raises
    :class:`InputError` on the first bad input. Warnings raised meanwhile (a mesh that is not watertight) are
    printed as ``warning: ...`` lines when everything checks out. ``built`` (optional, a dict the caller
    keeps) memoises the scenes, fields and folders already built across calls, for a caller checking many
    configurations; their settings are checked when first built.
    """
    from hydra.core.global_hydra import GlobalHydra

    if isinstance(config.trials, bool) or not isinstance(config.trials, int) or config.trials < 1:
        raise InputError(f"trials={checks.show(config.trials)}, expected a positive number of trials per combination")
    loader = GlobalHydra.instance().config_loader() if GlobalHydra.instance().is_initialized() else None
    try:
        jobs = _job_overrides(config, loader)
    except (HydraException, OmegaConfBaseException) as error:
        raise InputError(_describe(error)) from error
    distinct = {tuple(o for o in job if not o.startswith("trial=")): job for job in jobs}
    given = set(config.hydra.overrides.task)
    built = {} if built is None else built
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for plain, job in distinct.items():
            if loader is None or given.issuperset(plain):  # no sweep but the trials: the master config it is
                cfg = config
            else:
                try:
                    cfg = loader.load_sweep_config(config, list(job))
                except (HydraException, OmegaConfBaseException) as error:
                    raise InputError(_describe(error)) from error
            _check_job(cfg, built)
    shown = set()
    for warning in caught:
        if issubclass(warning.category, UserWarning) and str(warning.message) not in shown:
            shown.add(str(warning.message))
            print(f"warning: {_one_line(warning.message)}", file=sys.stderr, flush=True)
    return len(jobs)
