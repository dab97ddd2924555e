"""Plug-ins from the user's own folder: planners, scenes, fields and priors next to the built-ins, no edit to ipp.

One documented way (``examples/custom_planner/`` is a complete plug-in folder with its README)::

    ipp sweep --plugins DIR[,DIR2] planner=ipp,coverage,mine                  # the command
    IPP_PLUGINS=DIR[:DIR2] python -m ipp.sweep planner=ipp,coverage,mine      # the same, os.pathsep-separated

A plug-in folder holds Python modules (``mine.py``) and Hydra configs laid out like the built-in groups
(``planner/NAME.yaml``, ``scene/NAME.yaml``, ``field/NAME.yaml``, ``prior/NAME.yaml``), each naming its class or
function by ``_target_: mine.MinePlanner`` and declaring its settings with defaults; the target's annotations type
them (``max_range: float``), checked before any trial runs, and a sweep over planners sets one planner's with
``planners.NAME.KEY=...`` (:mod:`ipp.config`). :func:`activate` puts each folder on ``sys.path`` (after the
installed packages: a plug-in never shadows ipp or a dependency) and exports :data:`ENV`, so the sweep's worker
processes, which call :func:`activate_from_env` at the start of each trial, import the same modules;
:func:`with_searchpath` adds each folder to Hydra's search path (``hydra.searchpath=['file://DIR']``), so the
user's configs compose next to the built-ins. A missing folder is bad input: :class:`PluginError`, one line
naming it (exit 2). A plug-in's code version (:func:`code_versions`, a hash of its folder's ``.py`` and
``.yaml`` files) is recorded with every trial, next to ipp's.

The protocol, as a plug-in receives it (the built-ins follow the same one):

* **planner** (``planner/NAME.yaml``, ``_target_`` a class built once per trial with its settings): the mission
  calls ``plan(world, gmap, start, elapsed, remaining, rng) -> Trajectory`` at every replan, with the
  :class:`ipp.planners.base.World` (scene, camera, ESDF, viewpoint library, best-yaw table, trajectory settings,
  mission clock; helpers ``reachable``, ``safe_trajectory``, ``is_safe``), the current map ``gmap``
  (:class:`ipp.map.SurfaceMap`, read only: ``mean`` (F,), ``variance`` (F,), ``mapped`` (F,),
  ``information_gain()``, ``copy()``), the pose ``start`` (4,) = x, y, z (m), yaw (rad), the flight time used
  and left (s) and the trial's planner stream ``rng`` (``numpy.random.Generator``). It returns an
  :class:`ipp.trajectory.Trajectory` from ``start``, and keeps one line per fallback of its last plan in
  ``notes`` (counted, recorded); ``name`` names it in records and errors. The full contract is the docstring
  of :class:`ipp.planners.base.Planner`.
* **scene** (``scene/NAME.yaml``, ``# @package _global_`` like the built-ins, ``scene._target_`` a function):
  called with its settings and ``margin`` (m, the camera's range); returns an :class:`ipp.scenes.Scene`
  (``ipp.scenes.from_file`` makes one from an STL / OBJ / PLY file).
* **field** (``field/NAME.yaml``): called with its settings, ``scene=`` and, if it declares a keyword parameter
  ``rng``, the trial's field stream; returns the ground truth (F,) at the scene's facets, in [0, 1]
  (``ipp.fields.from_csv`` reads an ``x,y,z,value`` export, ``ipp.fields.normalize`` scales).
* **prior** (``prior/NAME.yaml``): called with its settings, ``scene=``, ``cache=`` (a folder or None) and, if it
  declares ``rng``, the trial's prior stream; returns an :class:`ipp.priors.Prior` (``mean`` (F,), ``cov``
  (F, F) symmetric PSD).

What a plug-in must not do: change the map it is given (fuse into ``gmap.copy()`` to experiment; the mission's
fusion is the map's only writer), draw from global random state (``numpy.random.*``, ``random``: the stream it
is passed makes trial i the same trial for every planner, on every machine), return a colliding, NaN/inf,
wrong-shape or teleporting trajectory, or one that ends out of reach. The guard (:mod:`ipp.guard`) checks every
plan before it is flown: the map's fingerprint (mean and covariance) and the global RNG states before and
after ``plan()``, the trajectory's shape and finiteness, its start, the flight check, and that its end is in
the flight box with a library viewpoint in sight. A breach is never flown: the trial fails with one line
naming the planner and the breach (recorded in ``_failed/``), and the sweep goes on.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Iterable, Mapping, MutableMapping, Sequence
from pathlib import Path

ENV = "IPP_PLUGINS"
"""Environment variable: plug-in folders, ``os.pathsep``-separated (``:`` on POSIX, ``;`` on Windows)."""
SEARCHPATH_KEY = "hydra.searchpath"


class PluginError(ValueError):
    """A plug-in folder that cannot be used (missing, not a folder): one line naming it. Bad input: the
    commands print ``error: <message>`` and exit 2."""


def parse(spec: str, separator: str = os.pathsep) -> list[str]:
    """The non-empty entries of ``spec`` split at ``separator`` (an empty string: none)."""
    return [part.strip() for part in str(spec).split(separator) if part.strip()]


def validate(folders: Iterable[str | os.PathLike], origin: str = ENV) -> list[Path]:
    """Each of ``folders`` as an absolute, resolved :class:`Path`, in order, without repeats; a missing one or a
    file raises :class:`PluginError` naming it and ``origin`` (where it was given)."""
    found: list[Path] = []
    for folder in folders:
        path = Path(folder).expanduser()
        if not path.is_dir():
            what = "is a file" if path.exists() else "does not exist"
            raise PluginError(f"{origin}: plug-in folder {str(folder)!r} {what}, expected a folder of plug-in "
                              f"modules and configs (planner/NAME.yaml, ...)")
        path = path.resolve()
        if path not in found:
            found.append(path)
    return found


def activate(folders: Iterable[str | os.PathLike], origin: str = ENV,
             environ: MutableMapping[str, str] | None = None) -> list[Path]:
    """Make ``folders`` importable here and in every worker process started after this call.

    Validates them (:func:`validate`), appends each to ``sys.path`` unless there already (idempotent; after
    the installed packages, so a plug-in never shadows ipp or a dependency), and merges them into
    ``environ[ENV]`` (default ``os.environ``; workers inherit it). Returns every active folder (the
    environment's first, then ``folders``), as absolute paths.
    """
    environ = os.environ if environ is None else environ
    given = validate(folders, origin)
    active = validate(parse(environ.get(ENV, "")), ENV) if environ.get(ENV) else []
    active += [path for path in given if path not in active]
    for path in active:
        if str(path) not in sys.path:
            sys.path.append(str(path))
    if active:
        environ[ENV] = os.pathsep.join(str(path) for path in active)
    return active


def activate_from_env(environ: MutableMapping[str, str] | None = None) -> list[Path]:
    """The folders of ``environ[ENV]`` (default ``os.environ``) on ``sys.path`` (:func:`activate`): called at
    the start of the sweep's entry point and of each trial, so a worker process imports the user's modules.
    Returns them (``[]`` when the variable is unset or empty); a missing folder raises :class:`PluginError`."""
    environ = os.environ if environ is None else environ
    return activate([], ENV, environ)


def _quoted(text: str) -> str:
    """``text`` as a quoted string of Hydra's override grammar (a path may hold spaces, commas, ``=``)."""
    return "'" + text.replace("\\", "\\\\").replace("'", "\\'") + "'"


def searchpath_entry(folder: Path) -> str:
    """Hydra's search-path entry of a plug-in folder: ``file://`` and its absolute path."""
    return f"file://{Path(folder).absolute().as_posix()}"


def with_searchpath(overrides: Sequence[str], folders: Sequence[Path]) -> list[str]:
    """``overrides`` (a Hydra command line's arguments) with each of ``folders`` on Hydra's search path.

    Adds one ``hydra.searchpath=[...]`` override listing the folders (idempotent: a folder already listed in
    an override of the command line is not added twice); an existing ``hydra.searchpath=[...]`` override of
    the user is kept and the folders are appended to it. With no folders, ``overrides`` unchanged.
    """
    overrides = list(overrides)
    if not folders:
        return overrides
    entries = [searchpath_entry(folder) for folder in folders]
    for index, argument in enumerate(overrides):
        key, sep, value = argument.partition("=")
        if sep and key.lstrip("+~") == SEARCHPATH_KEY:
            missing = [entry for entry in entries if entry not in value]
            if not missing:
                return overrides
            body = value.strip()
            if not (body.startswith("[") and body.endswith("]")):
                raise PluginError(f"{argument}: expected hydra.searchpath=[...] (a list) next to --plugins/{ENV}")
            inner = body[1:-1].strip()
            listed = ([inner] if inner else []) + [_quoted(entry) for entry in missing]
            overrides[index] = f"{key}=[{','.join(listed)}]"
            return overrides
    return overrides + [f"{SEARCHPATH_KEY}=[{','.join(_quoted(entry) for entry in entries)}]"]


def source_hash(folder: Path) -> str:
    """SHA-256 over the ``.py`` and ``.yaml`` files under ``folder`` (relative path and bytes of each, sorted
    by path): a plug-in's code version, recorded with its trials."""
    folder = Path(folder)
    digest = hashlib.sha256()
    files = [path for path in folder.rglob("*") if path.suffix in (".py", ".yaml") and path.is_file()
             and "__pycache__" not in path.parts]
    for path in sorted(files, key=lambda p: p.relative_to(folder).as_posix()):
        digest.update(path.relative_to(folder).as_posix().encode() + b"\x00" + path.read_bytes() + b"\x00")
    return digest.hexdigest()


def code_versions(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """``{folder: source_hash(folder)}`` of the active plug-in folders (``environ[ENV]``; ``{}`` without any)."""
    environ = os.environ if environ is None else environ
    return {str(path): source_hash(path) for path in validate(parse(environ.get(ENV, "")), ENV)}
