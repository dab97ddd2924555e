"""The typed config: one schema per node (Hydra structured configs; :mod:`ipp.registry` stores them).

- The top level and the nodes the sweep reads itself (``library``, ``trajectory``, ``mission``, ``metrics``,
  ``fleet``, ``geodesic``, ``records``) are the dataclasses below: Hydra checks every value's type while it
  composes, :func:`check` the ranges declared with :func:`setting` (and that floats are finite).
- A group's node (``scene``, ``field``, ``prior``, ``map``, ``sensor``, ``planner``; built-in or a plug-in's) is
  typed by its ``_target_``'s annotated signature (:func:`target_schema`): a plug-in writes no schema code.
  :func:`check_node` checks a node against it; ranges are the component's own checks (one-line ValueError).
- ``planners`` / ``priors``: the per-option registries (:mod:`ipp.registry`, which also stores the whole schema in
  Hydra's ConfigStore): ``planners.NAME.KEY`` for every planner option NAME, typed like NAME's node, plus
  ``planners.all.KEY`` for a setting several planners share; :func:`ipp.config.effective` applies a trial's own.

Every error is one line naming the key, the value and what was expected (:func:`describe`).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import ValidationError

from ipp import checks
from ipp.facets import FACET_CENTERS, FACET_DISTANCES
from ipp.fleet import START_RULES
from ipp.geodesic import METHODS
from ipp.imaging import CLOCKS, YAWS
from ipp.mission import TRACES
from ipp.planners.base import LIBRARY_KINDS
from ipp.trajectory import END_DERIVATIVES, MIN_SEGMENT_TIME, RULES

SCHEMA = "ipp_schema"
"""Name of the top-level schema in Hydra's ConfigStore; conf/config.yaml lists it first in its defaults."""
REGISTRIES = {"planner": "planners", "prior": "priors"}
"""Config group → its registry node of per-option settings."""
SHARED = "all"
"""The registry entry whose settings apply to every option that has the key (``planners.all.max_range``)."""
PASSED = ("self", "scene", "rng", "margin")
"""Parameters the trial passes to a target itself (the builder protocol: the scene, the trial's random stream,
the flight box's margin), not settings: no schema types them."""
KINDS = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}


def setting(default, what: str | None = None, *, low=None, high=None, above=None, choices=None, factory=None):
    """A schema field with its range: ``low <= value <= high``, ``value > above``, ``value in choices``;
    ``what`` is the message's "expected ..." text (built from the range when None)."""
    meta = {"what": what, "low": low, "high": high, "above": above, "choices": choices}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class Library:
    """§IV-D.2 / §IV-E.1 viewpoint library (conf/library/)."""
    kind: str = setting("shell", choices=LIBRARY_KINDS)
    spacing: float = setting(4.0, "a positive distance in m", above=0)
    band: list[float] = setting(None, "[near, far] in m with 0 <= near < far", factory=lambda: [3.0, 5.0])
    n_yaws: int = setting(36, "a positive integer", low=1)
    yaw_spacing: float = setting(1.5, "a positive distance in m", above=0)


@dataclass
class EndConstraints:
    """How a trajectory meets its ends and the yaw-rate limit (:class:`ipp.trajectory.EndConstraints`; issue 27
    row 5: the authors' code ``up_to_snap``, ``false``, 0.01 s)."""
    fixed_derivatives: str = setting("all", choices=END_DERIVATIVES)
    yaw_rate_limit: bool = True
    min_segment_time: float = setting(MIN_SEGMENT_TIME, "a non-negative time in s", low=0)


@dataclass
class Trajectory:
    """§IV-D.1 polynomial trajectories (:class:`ipp.trajectory.Trajectory`, :class:`ipp.trajectory.Limits`)."""
    coefficients: int = setting(12, low=2)
    derivative: int = setting(4, low=1)
    time_rule: str = setting("authors", choices=RULES)
    enforce_limits: bool = True
    v_max: float = setting(4.0, "a positive speed in m/s", above=0)
    a_max: float = setting(3.0, "a positive acceleration in m/s²", above=0)
    yaw_rate_max_deg: float = setting(90.0, "a positive yaw rate in °/s", above=0)
    end_constraints: EndConstraints = field(default_factory=EndConstraints)


@dataclass
class Mission:
    """How the camera images (:class:`ipp.imaging.Imaging`)."""
    clock: str = setting("continuous", choices=CLOCKS)
    yaw: str = setting("trajectory", choices=YAWS)


@dataclass
class Metrics:
    trace: str = setting("mapped", choices=TRACES)


@dataclass
class Geodesic:
    method: str = setting("auto", choices=METHODS)
    facet_distance: str = setting("centroid", choices=FACET_DISTANCES)


@dataclass
class Fleet:
    """N UAVs sharing one map (:mod:`ipp.fleet`, which checks the node's cross-key rules)."""
    size: int = setting(1, "a positive number of UAVs", low=1)
    separation: float = setting(2.0, "a non-negative distance in m", low=0)
    start: str = setting("nearest", choices=START_RULES)
    spacing: float = setting(4.0, "a positive distance in m", above=0)
    starts: Any = None  # [[x, y, z, yaw], ...] or null: ipp.fleet checks the poses
    retries: int = setting(2, "a non-negative integer", low=0)


@dataclass
class Records:
    """What a trial keeps in ``_aux/`` (:func:`ipp.frames.frame_cap` checks ``frames``: "all" or an int)."""
    frames: Any = "all"
    frames_mb: float = setting(32.0, "a positive finite number of MB", above=0)


@dataclass
class SceneKeys:
    """Keys of the scene node the sweep reads itself (``Scene.with_rules``)."""
    facet_center: str = setting("centroid", choices=FACET_CENTERS)


@dataclass
class FieldKeys:
    """Keys of the field node the sweep reads itself (:data:`ipp.config.SWEEP_KEYS`)."""
    fixed: bool = False


@dataclass
class PriorKeys:
    """Keys of the prior node the sweep reads itself (:mod:`ipp.learn`, which checks the bounds' order)."""
    learn: bool = False
    learn_every: int = setting(1, "a positive integer", low=1)
    learn_variance: list[float] = setting(None, "[low, high], 0 < low < high", factory=lambda: [0.01, 100.0])
    learn_lengthscale: list[float] = setting(None, "[low, high] in m, 0 < low < high", factory=lambda: [1.0, 15.0])
    learn_per_octave: int = setting(4, "a positive integer", low=1)


SWEEP_SCHEMAS = {"scene": SceneKeys, "field": FieldKeys, "prior": PriorKeys}


@dataclass
class Settings:
    """The top level (conf/config.yaml). Groups' nodes are typed by their targets (:func:`target_schema`)."""
    experiment_name: str = "default"
    trials: int = setting(30, "a positive number of trials per combination", low=1)
    trial: int = setting(0, "a non-negative integer", low=0)
    seed: int = setting(0, "a non-negative integer", low=0)
    budget: float = setting(120.0, "a positive flight time in s", above=0)
    results_dir: str = "results"
    cache_dir: Any = None  # a folder or null: ipp.preflight checks (a str field would cast cache_dir=0 to "0")
    n_jobs: int = 2  # ≠ 0: ipp.preflight (-1: all CPUs)
    rerun_stale: bool = False
    records: Records = field(default_factory=Records)
    geodesic: Geodesic = field(default_factory=Geodesic)
    mission: Mission = field(default_factory=Mission)
    metrics: Metrics = field(default_factory=Metrics)
    fleet: Fleet = field(default_factory=Fleet)
    trajectory: Trajectory = field(default_factory=Trajectory)
    library: Library = field(default_factory=Library)
    scene: Any = None
    field: Any = None
    prior: Any = None
    map: Any = None
    sensor: Any = None
    planner: Any = None


NODES = ("library", "trajectory", "mission", "metrics", "fleet", "geodesic", "records")
"""The top-level nodes the sweep reads itself, each a dataclass above."""
ROOT = [Settings]
"""The top-level schema as last registered (:func:`ipp.registry.register`: :class:`Settings` with the registries),
which :func:`describe` reads the expected types of keys from."""


# -- one-line errors ---------------------------------------------------------------------------------------------


def expected(hint) -> str:
    """What a value of type ``hint`` is, for a message (``float`` → "a finite number", ``int | None`` → "an
    integer or null")."""
    kind, nullable = _plain(hint)
    text = KINDS.get(kind, "a list" if kind is list else "a value")
    return text + (" or null" if nullable else "")


def _plain(hint) -> tuple[Any, bool]:
    """``(one plain kind or None, nullable)`` of a hint: ``float | None`` → (float, True), ``list[float]`` → list."""
    options = typing.get_args(hint) if typing.get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    kinds = {str if o is Path else typing.get_origin(o) or o for o in options if o is not type(None)}
    kind = next(iter(kinds)) if len(kinds) == 1 else None
    return (list if kind in (list, tuple) else kind), type(None) in options


def _value(text: str):
    """An override's value as the message shows it (parsed as Hydra parses it: 'abc' quoted, 1.5 bare)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        return OverridesParser.create().parse_overrides([f"k={text}"])[0].value()
    except HydraException:
        return text


_MERGING = re.compile(r"Error merging override (\S+?)=(.*)$")
_CONVERT = re.compile(r"(?:converted to|is not a valid) (\w+)")
_OMEGA_KINDS = {"Float": float, "float": float, "Integer": int, "int": int, "Boolean": bool, "bool": bool,
                "String": str, "str": str}


def describe(error: BaseException) -> str | None:
    """One line for a type error of the schema (Hydra's "Error merging override K=V" with OmegaConf's
    ValidationError as its cause, or the ValidationError alone): ``budget='abc', expected a finite number``.
    None when ``error`` is not one."""
    cause = error.__cause__ if isinstance(error.__cause__, ValidationError) else error
    if not isinstance(cause, ValidationError):
        return None
    text = str(cause).splitlines()[0] if str(cause) else ""
    merging = _MERGING.search(str(error).splitlines()[0]) if cause is not error else None
    key = merging.group(1).lstrip("+~") if merging else getattr(cause, "full_key", "") or "?"
    value = _value(merging.group(2)) if merging else getattr(cause, "value", None)
    kind = _CONVERT.search(text)
    what = _declared(key) or (expected(_OMEGA_KINDS.get(kind.group(1))) if kind else _flat(text))
    return f"{key}={checks.show(value)}, expected {what}"


def _declared(key: str) -> str | None:
    """What the schema expects at ``key``: the "expected ..." text a field declares (``budget``: "a positive
    flight time in s"), so a wrong type and a wrong range read alike, else its type's (``planners.ipp.population``:
    "an integer or null"); None for a key outside the registered schema."""
    *path, leaf = key.split(".")
    node = ROOT[0]
    for part in path:
        node = typing.get_type_hints(node).get(part) if dataclasses.is_dataclass(node) else None
    if not dataclasses.is_dataclass(node):
        return None
    fields = {spec.name: spec for spec in dataclasses.fields(node)}
    if leaf not in fields:
        return None
    return fields[leaf].metadata.get("what") or expected(typing.get_type_hints(node)[leaf])


def _flat(text: str) -> str:
    return "; ".join(line.strip() for line in str(text).splitlines() if line.strip())


# -- ranges ------------------------------------------------------------------------------------------------------


class RangeError(ValueError):
    """A value outside its schema's range (one line naming the key)."""


def _in_range(value, meta: dict, hint) -> bool:
    kind, _ = _plain(hint)
    if value is None:
        return True
    if kind is float and not (isinstance(value, (int, float)) and not isinstance(value, bool)
                              and math.isfinite(value)):
        return False
    if meta.get("choices") is not None and value not in meta["choices"]:
        return False
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return not ((meta.get("low") is not None and value < meta["low"])
                    or (meta.get("high") is not None and value > meta["high"])
                    or (meta.get("above") is not None and value <= meta["above"]))
    return True


def _range_text(meta: dict, hint) -> str:
    if meta.get("what"):
        return meta["what"]
    if meta.get("choices") is not None:
        return "one of " + ", ".join(meta["choices"])
    kind = expected(hint)
    if meta.get("low") is not None:
        return f"{kind} >= {meta['low']}"
    return kind


def check_values(node, schema, prefix: str) -> None:
    """Every field of dataclass ``schema`` present in ``node`` within its declared range (floats finite; list
    elements too). Raises :class:`RangeError` naming ``prefix + key``."""
    hints = typing.get_type_hints(schema)
    for spec in dataclasses.fields(schema):
        if spec.name not in node:
            continue
        if dataclasses.is_dataclass(hints[spec.name]):  # a nested node (trajectory.end_constraints)
            check_values(node[spec.name], hints[spec.name], f"{prefix}{spec.name}.")
            continue
        value, hint = node[spec.name], hints[spec.name]
        items = list(value) if isinstance(value, (ListConfig, list)) else [value]
        inner = typing.get_args(hint)[0] if _plain(hint)[0] is list and typing.get_args(hint) else hint
        if not all(_in_range(item, dict(spec.metadata), inner) for item in items):
            raise RangeError(f"{prefix}{spec.name}={checks.show(_plain_value(value))}, expected "
                             f"{_range_text(dict(spec.metadata), hint)}")


def _plain_value(value):
    return OmegaConf.to_container(value) if isinstance(value, (DictConfig, ListConfig)) else value


def check(cfg: DictConfig) -> None:
    """The top level's and :data:`NODES`' ranges, and the sweep's own keys of the field and prior nodes (types
    and ranges: those nodes are typed by their targets)."""
    check_values(cfg, Settings, "")
    for name in NODES:
        check_values(cfg[name], typing.get_type_hints(Settings)[name], f"{name}.")
    for group, schema in SWEEP_SCHEMAS.items():
        check_node(cfg[group], schema, f"{group}.")


# -- schemas of targets (groups' nodes, plug-ins) ----------------------------------------------------------------


def _typed(hint):
    """An OmegaConf-supported type for a parameter's hint: int, float, bool, str (Path too), Optional of those,
    a list of them; anything else Any (the component checks it)."""
    kind, nullable = _plain(hint)
    if kind in KINDS:
        return Optional[kind] if nullable else kind  # noqa: UP045 (as above)
    if kind is list:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        inner = typing.get_args(args[0]) if args else ()
        element = inner[0] if len(inner) == 1 and inner[0] in KINDS else Any
        return Optional[list[element]] if nullable else list[element]  # noqa: UP045 (as above)
    return Any


@functools.cache
def target_schema(target: str) -> type:
    """A dataclass typing the settings of ``target`` (dotted path of a class or function) from its annotated
    signature, as hydra-zen's ``builds(populate_full_signature=True)`` does: one field per keyword parameter,
    its annotation's type (:func:`_typed`), no defaults (unset: the node's own values are checked). Raises
    ImportError/AttributeError when the target cannot be imported."""
    from hydra.utils import get_object

    obj = get_object(target)
    function = obj.__init__ if inspect.isclass(obj) else obj
    try:
        hints = typing.get_type_hints(function)
    except (NameError, TypeError):  # an annotation that does not evaluate: untyped (the component checks)
        hints = {}
    parameters = [p for p in inspect.signature(obj).parameters.values()
                  if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name not in PASSED]
    specs = [(p.name, _typed(hints.get(p.name, Any)), field(default=MISSING)) for p in parameters]
    return dataclasses.make_dataclass(f"Settings_{target.replace('.', '_')}", specs)


def as_floats(node, schema) -> None:
    """Write an int given to a float setting of ``schema`` back as that float (``max_range=9`` → 9.0), in place:
    the value a trial runs and records does not depend on how the number was spelled (or by which name)."""
    hints = typing.get_type_hints(schema)
    for key in list(node):
        if key in hints and _plain(hints[key])[0] is float and not OmegaConf.is_missing(node, key):
            value = node[key]
            if isinstance(value, int) and not isinstance(value, bool):
                node[key] = float(value)


def check_node(node, schema, prefix: str) -> None:
    """Each key of ``node`` that ``schema`` types holds a value of that type (OmegaConf's check, wrapped into
    one line) and within its range (:func:`check_values`); floats finite. Raises RangeError."""
    typed = OmegaConf.structured(schema)
    names = {spec.name for spec in dataclasses.fields(schema)}
    for key in node:
        if key not in names or OmegaConf.is_missing(node, key):
            continue
        value = node[key]
        hint = typing.get_type_hints(schema)[key]
        if _plain(hint)[0] is bool and value is not None and not isinstance(value, bool):  # OmegaConf takes 0/1
            raise RangeError(f"{prefix}{key}={checks.show(value)}, expected {expected(hint)}")
        if _plain(hint)[0] is str and value is not None and not isinstance(value, str):  # OmegaConf would cast
            raise RangeError(f"{prefix}{key}={checks.show(value)}, expected {expected(hint)} (to pass it as "
                             f"text, quote it: {prefix}{key}='{value}')")
        try:
            typed[key] = value
        except ValidationError:
            raise RangeError(f"{prefix}{key}={checks.show(_plain_value(value))}, expected {expected(hint)}") from None
    check_values(node, schema, prefix)
