"""A trial's configuration: what it records and hashes, its file name, and the nodes its components are built from.

The configuration hash (:func:`config_hash`) is the SHA-256 of :func:`recorded_config` without the keys that say
which trial, where and how (:data:`HASH_EXCLUDED`); it leaves the code out on purpose (an edit that changes no
result must not rerun a whole sweep). Input files a setting names (``scene.path``, ``field.path``) count by their
contents: their SHA-256 is part of the recorded configuration (:data:`INPUT_DIGESTS`), so editing the file reruns
the trials. A trial's file name is made of plain names only (:data:`STEM_PARTS`); anything else is bad input.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ipp import checks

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
SWEEP_KEYS = {"field": ("fixed",), "prior": ("learn", "learn_every", "learn_variance", "learn_lengthscale",
                                             "learn_per_octave")}
"""Keys of a group's node that the sweep reads itself and its ``_target_`` does not take (``field.fixed``: one
field for every trial); :func:`component` removes them before instantiating. The one list of such keys."""
OPTIONS = "options"
"""Top-level node of settings of one option of a group (``options.greedy_time`` for planner=ipp), taken by that
option's yaml as ``${options.<key>}``, so that one override composes with every option of the group."""
_OPTION_REFERENCE = re.compile(r"\$\{" + OPTIONS + r"\.(\w+)\}")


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
    """The resolved configuration a trial records and hashes: every leaf, except the :data:`OPTIONS` leaves that
    none of its other settings refers to (a coverage trial's ``options.greedy_time``). So a switch of an option
    this trial does not use leaves it equal (reused on resume), and the trial records only the options it ran.
    A configuration naming input files (``scene.path``) gains :data:`INPUT_DIGESTS`, their contents' SHA-256
    (:func:`input_files`): the path says where, the digest what was read."""
    plain = OmegaConf.to_container(cfg, resolve=True)
    if OPTIONS in plain:
        raw = OmegaConf.to_container(cfg, resolve=False)
        raw.pop(OPTIONS)
        used = set(_OPTION_REFERENCE.findall(json.dumps(raw, default=str)))
        plain[OPTIONS] = {key: value for key, value in plain[OPTIONS].items() if key in used}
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

