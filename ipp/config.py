"""A trial's configuration: what it records and hashes, its file name, and the nodes its components are built from.

The configuration hash (:func:`config_hash`) is the SHA-256 of :func:`recorded_config` without the keys that say
which trial, where and how (:data:`HASH_EXCLUDED`); it leaves the code out on purpose (an edit that changes no
result must not rerun a whole sweep). Input files a setting names (``scene.path``, ``field.path``) count by their
contents: their SHA-256 is part of the recorded configuration (:data:`INPUT_DIGESTS`), so editing the file reruns
the trials. A trial's file name is made of plain names only (:data:`STEM_PARTS`); anything else is bad input.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import os
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf, open_dict

from ipp import checks, schema
from ipp.schema import REGISTRIES, SHARED

HASH_EXCLUDED = ("trial", "trials", "results_dir", "cache_dir", "n_jobs", "rerun_stale", "records")  # which, where,
# how (records: what _aux/ keeps for the viewer): not what is computed.
# The protocol group (conf/protocol/) records no name or node of its own: it only sets leaves, so equal leaves are
# equal configurations whatever set them.
NOT_SETTINGS = (*HASH_EXCLUDED, "seed")
"""Top-level config keys that are not settings: the hash-excluded ones, and the seed (with the trial index it names
a trial's random draws, not a configuration). Recorded in every trial (``not_settings``): analysis reads it there."""
INPUT_DIGESTS = "input_sha256"
"""Top-level key of :func:`recorded_config`: SHA-256 of every input file a setting names (:func:`input_files`), so
editing the file changes the configuration hash (its trials rerun) and the settings analysis compares."""
STEM_PARTS = ("experiment_name", "scene", "field", "prior", "planner")
"""What a trial's file name is made of (:func:`trial_stem`), besides seed, trial and hash: each is checked to be one
plain name (:func:`ipp.checks.file_part`), so nothing is written outside results_dir."""
SWEEP_KEYS = {"scene": ("facet_center",), "field": ("fixed",),
              "prior": ("learn", "learn_every", "learn_variance", "learn_lengthscale", "learn_per_octave")}
"""Keys of a group's node that the sweep reads itself and its ``_target_`` does not take (``field.fixed``: one
field for every trial); :func:`component` removes them before instantiating. The one list of such keys."""
ALIASES = {"options.max_range": "planners.all.max_range", "options.greedy_time": "planners.ipp.greedy_time",
           "options.viewpoints": "planners.coverage.viewpoints", "options.spd_method": "priors.spd.method"}
"""Deprecated override keys (before issue 25) → their one name now: the same setting, the same config hash."""
CONFIG_SCHEMA = 2
"""Recorded per trial (``config_schema``): 2 = the typed config of issue 25 (registries, no ``options`` node,
no ``seed: null`` keys), whose hashes differ from those of the trials recorded before (no ``config_schema``)."""


def input_files(plain: dict) -> dict[str, str]:
    """The input files a resolved configuration names: ``{dotted key: path}`` for every string leaf called ``path``
    or ``*_path`` (``scene.path``, ``field.path``), outside :data:`HASH_EXCLUDED`."""
    found = {}

    def walk(node: dict, prefix: str) -> None:
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            elif isinstance(value, str) and (key == "path" or str(key).endswith("_path")):
                found[f"{prefix}{key}"] = value

    walk({k: v for k, v in plain.items() if k not in HASH_EXCLUDED}, "")
    return found


def file_digest(path: str) -> str | None:
    """SHA-256 of the file's bytes (``path`` as the components open it: ``~`` expanded, relative to the working
    folder), or None if it cannot be read (its trial then fails on opening it, and says so)."""
    digest = hashlib.sha256()
    try:
        with open(Path(path).expanduser(), "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    except OSError:
        return None
    return digest.hexdigest()


def recorded_config(cfg: DictConfig) -> dict:
    """The resolved configuration a trial records and hashes: every leaf of its :func:`effective` configuration
    (its own planner's and prior's settings applied, the registries gone). So a setting of another option
    (``planners.coverage.viewpoints`` in an ipp trial) leaves it equal (reused on resume), and a setting's old
    name (:data:`ALIASES`) gives the same hash. A configuration naming input files (``scene.path``) gains
    :data:`INPUT_DIGESTS`, their contents' SHA-256 (:func:`input_files`): the path says where, the digest what
    was read."""
    node = effective(cfg)
    if "hydra" in node:  # a composed configuration as the pre-flight holds it: the job's, without Hydra's node
        node = OmegaConf.masked_copy(node, [key for key in node if key != "hydra"])
    plain = OmegaConf.to_container(node, resolve=True)
    files = input_files(plain)
    if files:  # only then: the hash of every other configuration is what it was
        plain[INPUT_DIGESTS] = {key: file_digest(path) for key, path in files.items()}
    return plain


def config_hash(cfg: DictConfig) -> str:
    """SHA-256 of :func:`recorded_config` without the trial index and where things are written."""
    plain = recorded_config(cfg)
    for key in HASH_EXCLUDED:
        plain.pop(key, None)
    return hashlib.sha256(json.dumps(plain, sort_keys=True, default=str).encode()).hexdigest()


def component(cfg: DictConfig, group: str) -> DictConfig:
    """``cfg[group]`` resolved, without the keys the sweep reads itself (:data:`SWEEP_KEYS`): what its
    ``_target_`` is called with. A node declaring ``cache: null`` gets ``cache_dir`` there (where the target
    caches, not a setting: the hash sees only the null)."""
    plain = OmegaConf.to_container(cfg[group], resolve=True)
    for key in SWEEP_KEYS.get(group, ()):
        plain.pop(key, None)
    if "cache" in plain and plain["cache"] is None:
        plain["cache"] = cfg.cache_dir
    return OmegaConf.create(plain)



def build_scene(cfg: DictConfig):
    """The trial's :class:`ipp.scenes.Scene`: ``cfg.scene`` (:func:`component`) with its flight box grown by the
    camera's range, then the facet rules ``scene.facet_center`` and ``geodesic.facet_distance`` applied
    (:meth:`ipp.scenes.Scene.with_rules`; the defaults return the scene as built)."""
    from hydra.utils import instantiate

    scene = instantiate(component(cfg, "scene"), margin=cfg.sensor.max_range)
    return scene.with_rules(cfg.scene.facet_center, cfg.geodesic.facet_distance)


def group_choices(cfg: DictConfig | None = None) -> dict[str, str]:
    """The config-group options of this job (``planner=...`` etc.): from ``cfg.hydra`` where the configuration
    holds it (the sweep's pre-flight composes every job with it), else Hydra's running job's; outside Hydra, {}."""
    if cfg is not None and "hydra" in cfg:
        return dict(cfg.hydra.runtime.choices)
    try:
        return dict(HydraConfig.get().runtime.choices)
    except ValueError:
        return {}


def labels(cfg: DictConfig, scene_name: str, digest: str) -> dict:
    choices = group_choices()
    target = {group: str(cfg[group]["_target_"]).rsplit(".", 1)[-1] for group in ("field", "prior", "planner")}
    target["map"] = str(cfg.map.kind)  # the map group's option is its kind (conf/map/)
    return {"experiment": cfg.experiment_name, "scene": scene_name,
            **{group: choices.get(group, target[group]) for group in ("field", "prior", "map", "planner")},
            "trial": int(cfg.trial), "seed": int(cfg.seed), "config_hash": digest}


def trial_stem(cfg: DictConfig, digest: str) -> str:
    """File name of a trial: readable labels (:data:`STEM_PARTS`: the experiment name and the group choices) plus
    the configuration hash (so changed settings rerun). A part that is not one plain name (a path separator,
    ``..``, NUL: :func:`ipp.checks.file_part`) raises a one-line ValueError naming it: nothing may land outside
    results_dir."""
    choices = group_choices(cfg)
    parts = {key: cfg.experiment_name if key == "experiment_name" else choices.get(key, key) for key in STEM_PARTS}
    for key, value in parts.items():
        checks.file_part(key, value)
    return "-".join(parts.values()) + f"-seed{int(cfg.seed)}-trial{int(cfg.trial):03d}-{digest[:10]}"


# -- the registries (planners.NAME.KEY, priors.NAME.KEY) and the old names ---------------------------------------


def aliases(overrides: list[str]) -> tuple[list[str], list[str]]:
    """``overrides`` with every deprecated key (:data:`ALIASES`) renamed, and one note per renamed key."""
    renamed, notes = [], []
    for override in overrides:
        key, sep, value = override.partition("=")
        prefix = key[:len(key) - len(key.lstrip("+~"))]
        new = ALIASES.get(key.lstrip("+~"))
        if sep and new:
            notes.append(f"{key.lstrip('+~')} is deprecated: it is {new} (same setting, same config hash)")
            override = f"{prefix}{new}={value}"
        renamed.append(override)
    return renamed, notes


def _task_overrides(cfg: DictConfig) -> list[str]:
    if "hydra" in cfg:
        return list(cfg.hydra.overrides.task)
    try:
        return list(HydraConfig.get().overrides.task)
    except ValueError:
        return []


@functools.cache
def _option_targets(group: str, plugins_env: str) -> dict[str, str]:
    """``{option: _target_}`` of a group's yaml files (built-in and plug-in folders of IPP_PLUGINS)."""
    from ipp import plugins
    from ipp.registry import _option_files

    folders = plugins.validate(plugins.parse(plugins_env))
    return {name: str(OmegaConf.load(path).get("_target_")) for name, path in _option_files(group, folders).items()}


def _own_option(cfg: DictConfig, group: str) -> str | None:
    """The option of ``group`` this configuration chose: Hydra's choice, else the one option whose yaml names
    the node's ``_target_`` (a configuration composed without Hydra's node)."""
    chosen = group_choices(cfg).get(group)
    if chosen:
        return chosen
    from ipp import plugins

    target = str(cfg[group].get("_target_"))
    names = [n for n, t in _option_targets(group, os.environ.get(plugins.ENV, "")).items() if t == target]
    return names[0] if len(names) == 1 else None


def _as_floats(node: DictConfig) -> None:
    """:func:`ipp.schema.as_floats` with the node's target's schema (a target that does not import: as it is,
    the pre-flight names it)."""
    try:
        typed = schema.target_schema(str(node.get("_target_")))
    except (ImportError, AttributeError, ValueError):
        return
    schema.as_floats(node, typed)


def effective(cfg: DictConfig) -> DictConfig:
    """The configuration a trial runs: each registry (``planners``, ``priors``: :data:`ipp.schema.REGISTRIES`)
    applied to its group's node and removed. ``planners.all.KEY`` sets KEY of the trial's planner if it has KEY,
    then ``planners.NAME.KEY`` where NAME is the trial's planner; unset entries (``???``) change nothing, and a
    ``planner.KEY=...`` of the command line wins over both (the one planner's own setting); an int given to a
    float setting becomes that float (one hash however it was spelled). ``cfg`` itself is not changed; without
    registries it is returned as it is."""
    if not any(node in cfg for node in REGISTRIES.values()):
        return cfg
    out = copy.deepcopy(cfg)
    given = {o.partition("=")[0].lstrip("+~") for o in _task_overrides(cfg)}
    with open_dict(out):
        for group, node in REGISTRIES.items():
            registry = out.pop(node, None)
            if registry is None:
                continue
            own = _own_option(cfg, group)
            takes = set(registry[own]) if own in registry else set(out[group])
            entries = [registry[SHARED]] + ([registry[own]] if own in registry and own != SHARED else [])
            for entry in entries:
                for key in entry:
                    if key in takes and not OmegaConf.is_missing(entry, key) and f"{group}.{key}" not in given:
                        out[group][key] = entry[key]
            _as_floats(out[group])
            if own is None and any(not OmegaConf.is_missing(e, k) for n, e in registry.items() if n != SHARED
                                   for k in e):
                raise ValueError(f"{group}._target_={cfg[group].get('_target_')!r}: cannot tell which {group} "
                                 f"option this is, expected a configuration composed by Hydra ({node}.NAME.* set)")
    return out
