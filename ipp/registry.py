"""The registries of per-option settings, and the whole schema in Hydra's ConfigStore (:func:`register`).

``planners.NAME.KEY`` for every planner option NAME on the search path (the built-ins, ipp/conf/planner/, and the
IPP_PLUGINS folders' planner/), typed like NAME's node (:func:`option_schema`: its target's annotated signature and
its yaml's keys), plus ``planners.all.KEY`` (:data:`ipp.schema.SHARED`) for a setting several planners share;
``priors.*`` likewise. Every entry is unset (``???``) until an override or the protocol sets it;
:func:`ipp.config.effective` applies a trial's own entries. An unknown NAME or KEY fails while composing, in one
line naming what exists (:func:`unknown_registry_key`), also when NAME is not in the sweep.
"""

from __future__ import annotations

import dataclasses
import keyword
from dataclasses import field
from importlib import resources
from pathlib import Path
from typing import Any

from omegaconf import MISSING, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from ipp.schema import REGISTRIES, ROOT, SCHEMA, SHARED, Settings, target_schema


def _option_files(group: str, folders) -> dict[str, Path]:
    """``{option: yaml file}`` of a group: the built-ins (ipp/conf/GROUP/), then each plug-in folder's GROUP/."""
    found = {p.name.removesuffix(".yaml"): Path(str(p)) for p in resources.files("ipp.conf").joinpath(group).iterdir()
             if p.name.endswith(".yaml")}
    for folder in folders:
        found.update({p.stem: p for p in sorted((Path(folder) / group).glob("*.yaml"))})
    return found


def option_schema(path: Path) -> type:
    """The settings of one option's yaml file: its target's typed signature (:func:`target_schema`) and the
    file's keys; a key the signature does not type (or a target that cannot be imported yet) is Any."""
    node = OmegaConf.load(path)
    keys = [k for k in node if k not in ("_target_", "defaults")]
    try:
        typed = {s.name: s.type for s in dataclasses.fields(target_schema(str(node._target_)))}
    except (ImportError, AttributeError, ValueError, OmegaConfBaseException):  # pre-flight reports the target
        typed = {}
    names = [*typed, *(k for k in keys if k not in typed)]
    specs = [(name, typed.get(name, Any), field(default=MISSING)) for name in names]
    return _dynamic(f"{path.parent.name}_{path.stem}_entry", specs)


def registry_schema(group: str, folders=()) -> type:
    """The ``planners`` (``priors``) node: one entry per option of ``group`` (:func:`option_schema`), and
    :data:`SHARED` with every key any option has (typed Any where the options disagree). An option named by a
    Python keyword (``planner=global``) has no entry (a dataclass field cannot be named so): its settings are
    ``planner.KEY`` and ``planners.all.KEY``."""
    entries = {name: option_schema(path) for name, path in _option_files(group, folders).items()
               if name.isidentifier() and not keyword.iskeyword(name) and name != SHARED}
    shared: dict[str, Any] = {}
    for entry in entries.values():
        for spec in dataclasses.fields(entry):
            shared[spec.name] = spec.type if shared.get(spec.name, spec.type) == spec.type else Any
    shared_entry = _dynamic(f"{group}_{SHARED}", [(k, t, field(default=MISSING)) for k, t in shared.items()])
    specs = [(SHARED, shared_entry), *sorted(entries.items())]
    return _dynamic(f"{group}_registry", [(n, t, field(default_factory=t)) for n, t in specs])


_DYNAMIC: dict[str, type] = {}  # the schema classes register() made, by name: module attributes (__getattr__)
_TAG = ["builtin"]  # the plug-in set the classes being made belong to (register() sets it): part of their names


def _dynamic(name: str, specs: list, bases: tuple = ()) -> type:
    """A dataclass made at run time that pickles by reference like a module-level one (a composed config holds
    its schema's classes; joblib's, submitit's or a cluster's workers unpickle it): named ``ipp.schema.<name>``,
    found again by :func:`__getattr__`."""
    made = dataclasses.make_dataclass(f"{name}_{_TAG[0]}", specs, bases=bases)
    made.__module__ = __name__
    _DYNAMIC[made.__name__] = made
    return made


def _tag(folders) -> str:
    """A name for a set of plug-in folders and their contents (:func:`ipp.plugins.source_hash`), so the classes of
    another set (a long-lived cluster worker running sweeps with other plug-ins) have other names."""
    import hashlib

    from ipp import plugins

    if not folders:
        return "builtin"
    text = "\0".join(f"{Path(f).absolute()}:{plugins.source_hash(Path(f))}" for f in folders)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def __getattr__(name: str) -> type:
    """A class of the registered schema (see :func:`_dynamic`); in a fresh worker process, registering first."""
    if name.startswith("__"):
        raise AttributeError(name)
    if name not in _DYNAMIC:
        register()
    if name not in _DYNAMIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return _DYNAMIC[name]


_REGISTERED: dict[str, type] = {}  # registry node -> its schema, as last registered


def unknown_registry_key(key: str) -> str | None:
    """The one-line message for an override of a registry key that does not exist (``planners.ipp.foo``,
    ``planners.mine.k``), naming what exists; None for a key outside the registries."""
    node, _, rest = key.partition(".")
    if node not in _REGISTERED:
        return None
    name, _, leaf = rest.partition(".")
    entries = {spec.name: spec.type for spec in dataclasses.fields(_REGISTERED[node])}
    group = next(g for g, n in REGISTRIES.items() if n == node)
    if name not in entries and keyword.iskeyword(name):
        return (f"{key}: {group} option {name!r} is named by a Python keyword and has no {node}.{name} entry, expected "
                f"{group}.{leaf or 'KEY'} with {group}={name}")
    if name not in entries:
        return f"{key}: no {group} option {name!r}, expected {node}.NAME.KEY with NAME one of {', '.join(entries)}"
    keys = [spec.name for spec in dataclasses.fields(entries[name])]
    owner = f"{group} option {name!r}" if name != SHARED else f"any {group} option"
    return f"{key}: no such setting of {owner}, expected one of {', '.join(keys)}" if leaf else None


def register(folders=None) -> None:
    """Store the top-level schema (with the registries of the built-in options and those of ``folders``,
    default the IPP_PLUGINS folders) as :data:`SCHEMA` in Hydra's ConfigStore. Idempotent; called when
    ``ipp.conf`` is imported and again by the entry point once the plug-in folders are active."""
    from hydra.core.config_store import ConfigStore

    from ipp import plugins

    if folders is None:  # a worker process: the IPP_PLUGINS folders, on sys.path (their targets are imported)
        folders = plugins.activate_from_env()
    _TAG[0] = _tag(folders)
    registries = {node: registry_schema(group, tuple(folders)) for group, node in REGISTRIES.items()}
    _REGISTERED.update(registries)
    top = _dynamic("Config", [(node, schema, field(default_factory=schema)) for node, schema in registries.items()],
                   bases=(Settings,))
    ROOT[0] = top  # where ipp.schema.describe reads a key's type
    ConfigStore.instance().store(name=SCHEMA, node=top)
