"""A trial's settings, as grouping and pairing see them: its recorded config flattened, without what is not a setting.

No silent mixing: trials are grouped by their config-group choices *and* their settings, the resolved
configuration recorded in each trial's metadata (``config``) without the trial's identity (seed, trial) and where
things were written (its ``not_settings``), and the code version that ran it (:func:`trial_settings`). Paired
comparisons hash the settings without what they vary (``pair_<dimension>``, :data:`PAIR_DIMENSIONS`) and compare the
arms' own settings where both record them (:func:`arms_agree`). Everything here is importable from
:mod:`analysis.load` too.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable

NOT_SETTINGS_KEY = "not_settings"
"""Metadata key of the top-level config keys that are not settings (which trial, where, how to run it, and the
seed, which with the trial index identifies a trial's random draws): the sweep records its ``ipp.sweep.NOT_SETTINGS``
in every trial; files written before that fall back to the installed ``ipp.sweep.NOT_SETTINGS``."""

ARM_NODES = ("options",)
"""Top-level config nodes whose leaves a trial records only when its own option reads them (ipp.sweep.OPTIONS: ipp
records ``options.greedy_time``, coverage ``options.viewpoints``): pairs compare them where both trials record them."""

PAIR_DIMENSIONS = {"planner": ("planner",), "prior": ("prior",), "fleet": ("fleet.size", "budget"),
                   "learn": ("prior.learn",)}
"""What a paired comparison varies → the settings it lets differ. Column ``pair_<dimension>`` hashes a trial's
settings without those keys (:func:`_loose`): two trials may pair only when it is equal. For a config group
(planner, prior) the hash also leaves out :data:`ARM_NODES`, and :func:`arms_agree` then compares the leaves of
that group and of ARM_NODES that both trials record (``options.max_range``: ipp at 12 m never pairs with random at
16 m)."""

ARM_COLUMN = "arm_settings"
"""Per-trial column: canonical JSON of the trial's settings under the pairing groups and :data:`ARM_NODES`."""

UNKNOWN_VERSION = "unknown"  # code_version of a trial recorded before the sweep wrote one

def not_settings(meta: dict) -> tuple[str, ...]:
    """The top-level config keys of a trial that are not settings: its metadata's ``not_settings`` list; for a
    file written before the sweep recorded it, the installed ``ipp.sweep.NOT_SETTINGS`` (imported only then:
    analysis reads records, and imports ipp for nothing else)."""
    recorded = meta.get(NOT_SETTINGS_KEY)
    if recorded is None:
        from ipp.sweep import NOT_SETTINGS  # old files only; never at import time

        return tuple(NOT_SETTINGS)
    if not (isinstance(recorded, list) and all(isinstance(k, str) for k in recorded)):
        raise ValueError(f"metadata {NOT_SETTINGS_KEY}={recorded!r}, expected a list of config keys")
    return tuple(recorded)

def settings(meta: dict) -> dict[str, str]:
    """A trial's settings: its recorded resolved ``config`` flattened to dotted keys → canonical JSON of the value,
    without the keys that are not settings (:func:`not_settings`). A trial without a recorded config falls back
    to ``{"config_hash": ...}``."""
    config = meta.get("config")
    if not isinstance(config, dict):
        return {"config_hash": json.dumps(str(meta.get("config_hash", "")))}
    excluded = not_settings(meta)
    flat: dict[str, str] = {}

    def walk(node, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            flat[prefix[:-1]] = json.dumps(node, sort_keys=True, default=str)

    for key, value in config.items():
        if key not in excluded:
            walk(value, f"{key}.")
    return flat

CODE_KEY = "code_version"
"""The pseudo-setting of :func:`trial_settings`: the first 12 hex digits of the code that ran the trial."""

def trial_settings(meta: dict) -> dict[str, str]:
    """What groups and pairs a trial: its :func:`settings` and :data:`CODE_KEY`, so that trials of two code versions
    are never pooled into one curve, row or claim, nor paired across versions (their groups are labelled
    ``code_version=...``)."""
    version = str(meta.get("code_version") or UNKNOWN_VERSION)
    return {**settings(meta), CODE_KEY: json.dumps(version[:12])}

def _digest(flat: dict[str, str]) -> str:
    return hashlib.sha256(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:16]

def _under(key: str, prefixes: tuple[str, ...]) -> bool:
    return any(key == p or key.startswith(f"{p}.") for p in prefixes)

def _without(flat: dict[str, str], *keys: str) -> dict[str, str]:
    """``flat`` without the keys equal to or under any of ``keys`` (dotted: "planner" drops "planner._target_")."""
    return {k: v for k, v in flat.items() if not _under(k, keys)}

def _is_group(dimension: str) -> bool:
    """Whether a PAIR_DIMENSIONS entry compares options of a config group (planner, prior), not leaf settings."""
    return PAIR_DIMENSIONS[dimension] == (dimension,)

def _loose(dimension: str) -> tuple[str, ...]:
    """The keys ``pair_<dimension>`` leaves out: what the comparison varies, and for a config group also
    :data:`ARM_NODES` (compared by :func:`arms_agree` where both arms record them)."""
    return (*PAIR_DIMENSIONS[dimension], *(ARM_NODES if _is_group(dimension) else ()))

def _arm_settings(flat: dict[str, str]) -> str:
    """:data:`ARM_COLUMN` of a trial: its settings under the config groups of PAIR_DIMENSIONS and ARM_NODES."""
    loose = tuple(key for d in PAIR_DIMENSIONS if _is_group(d) for key in _loose(d))
    return json.dumps({k: v for k, v in flat.items() if _under(k, loose)}, sort_keys=True)

def arms_agree(a: str, b: str, dimension: str, keys: set[str] | None = None) -> bool:
    """Whether two trials' :data:`ARM_COLUMN` values allow pairing them across ``dimension`` (their ``pair_``
    hashes being equal): every leaf of the dimension's keys and of :data:`ARM_NODES` that both record (and that is
    in ``keys``, when given) is equal, except the dimension's ``_target_`` (what differs: ipp vs random). A leaf
    only one records is that arm's own."""
    if not _is_group(dimension):
        raise ValueError(f"dimension={dimension!r}: arms_agree compares config groups "
                         f"({', '.join(d for d in PAIR_DIMENSIONS if _is_group(d))})")
    left, right = json.loads(a), json.loads(b)
    return all(left[k] == right[k] for k in left.keys() & right.keys()
               if _under(k, _loose(dimension)) and k != f"{dimension}._target_" and (keys is None or k in keys))


def varied_leaves(arms: Iterable[str]) -> set[str]:
    """The leaves whose values differ among the distinct :data:`ARM_COLUMN` values ``arms`` of one arm (a leaf
    some record and others not counts as differing)."""
    flats = [json.loads(a) for a in set(arms)]
    return {k for flat in flats for k in flat if len({json.dumps(f.get(k)) for f in flats}) > 1}

def _show(value: str | None) -> str:
    """A setting's value as a user would type it: 60 for 60.0, true, null, plain strings; "unset" if absent."""
    if value is None:
        return "unset"
    plain = json.loads(value)
    if isinstance(plain, bool) or plain is None:
        return json.dumps(plain)
    if isinstance(plain, float):
        return f"{plain:g}"
    return plain if isinstance(plain, str) else json.dumps(plain, separators=(",", ":"))

def setting_labels(flats: list[dict[str, str]]) -> list[str]:
    """Labels of the distinct settings of one set of choices: "key=value, ..." over the dotted keys whose values
    differ among them, sorted by key; [""] for a single setting. Values are shown as typed (60 for 60.0) unless
    that would make two labels equal (then as recorded)."""
    if len(flats) < 2:
        return [""] * len(flats)
    keys = sorted({k for flat in flats for k in flat if len({f.get(k) for f in flats}) > 1})
    labels = [", ".join(f"{k}={_show(flat.get(k))}" for k in keys) for flat in flats]
    if len(set(labels)) < len(labels):
        labels = [", ".join(f"{k}={flat.get(k, 'unset')}" for k in keys) for flat in flats]
    return labels
