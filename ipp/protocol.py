"""``protocol=paper|authors``: the paper's text or the authors' published code, every difference a switch.

The config group ``conf/protocol/`` has two files, ``paper.yaml`` (the default) and ``authors.yaml``, that set the
same leaves (``# @package _global_``) to each protocol's value; they are the one source of the differences:
:func:`switches` reads them. The group comes after the others in the defaults list, so its values win over the
groups' and an override on the command line wins over it: ``protocol=authors mission.clock=continuous`` is the
authors' protocol with the paper's clock.

How every switch composes with every option of the groups and is identified in the records:

- Each switch is a leaf present in every composed configuration: ``sensor.noise_sim``, ``mission.*``,
  ``trajectory.*``, ``metrics.trace``, ``field.fixed`` (config.yaml merges ``fixed`` into every field's node; the
  sweep reads it and removes it before calling the field, :data:`ipp.config.SWEEP_KEYS`), and ``library.kind``
  (``library.kind=lattice`` is ``library=lattice``: that group file is the shell's with ``kind`` changed). The
  authors' file picks the library group's option (``override /library: lattice``) instead of setting the leaf,
  so that ``library=lattice`` on the command line still wins over ``protocol=paper``; :func:`leaves` reads it as
  the leaf ``library.kind``.
- A setting of ONE option of a group (ipp's ``greedy_time``, coverage's ``viewpoints``, spd's ``method``) is switched
  by its one name in the registry of that group (:mod:`ipp.schema`): ``planners.ipp.greedy_time``,
  ``planners.coverage.viewpoints``, ``priors.spd.method``; a setting several planners share is one switch,
  ``planners.all.max_range`` (ipp and random). So ``planners.ipp.greedy_time=authors planner=ipp,coverage,random``
  composes for every planner, and ``planner.greedy_time=...`` still works for planner=ipp alone.
- A trial applies and records only its own planner's and prior's entries (:func:`ipp.config.effective`), under its
  planner's and prior's own keys (``planner.max_range``): a coverage trial records no ``greedy_time``, so switching
  it leaves the coverage trial's configuration equal and a resumed sweep reuses it. The old names
  (``options.max_range``, ...: :data:`ipp.config.ALIASES`) still work on the command line, with the same hash.
- The protocol records no name or node of its own (it only sets leaves), so equal leaves are equal
  configurations: ``protocol=authors`` has the same config hash as ``protocol=paper`` with every switch set to the
  authors' value by hand.

Settings of the authors' runs that are not switches here: 90 % bands on a 5 s grid are analysis options
(``python -m analysis.figures --level 0.9 --step 5``); the airliner's Euclidean Matérn prior
(``prior=matern_euclidean``) and start (``scene.start=``) are a scene's own settings. ``library.kind=lattice``
and ``planners.coverage.viewpoints=ring`` need a scene with ring lattices (the tank, or ``scene=file`` with
``scene.lattice`` / ``scene.coverage_lattice``), so ``protocol=authors`` runs on those.
"""

from __future__ import annotations

from importlib import resources

from omegaconf import DictConfig, OmegaConf

PROTOCOLS = ("paper", "authors")
"""The options of the ``protocol`` config group (conf/protocol/<name>.yaml); ``paper`` is the default."""
SWITCHED_GROUPS = ("library",)
"""Groups a protocol switches by choosing their option (``override /library: lattice``), not by setting leaves."""


def _read(name: str) -> DictConfig:
    return OmegaConf.create(resources.files("ipp.conf").joinpath(name).read_text())


def leaves(name: str) -> dict[str, object]:
    """The dotted leaves (``mission.clock`` → value) that conf/protocol/<name>.yaml sets, in file order.

    A group the file switches with ``defaults: [override /G: O]`` (``library``: a leaf set directly would beat a
    ``library=`` override on the command line) counts as the leaf ``G.kind`` = O, which every option of such a
    group records (conf/library/*.yaml); a protocol that does not switch the group has config.yaml's default
    option there."""
    if name not in PROTOCOLS:
        raise ValueError(f"protocol={name!r}, expected one of {', '.join(PROTOCOLS)}")
    node = _read(f"protocol/{name}.yaml")
    found = {f"{group}.kind": option for group, option in _default_choices(SWITCHED_GROUPS).items()}
    for entry in node.get("defaults", []):
        for key, option in entry.items():
            group = str(key).removeprefix("override ").lstrip("/")
            if group not in SWITCHED_GROUPS:
                raise ValueError(f"conf/protocol/{name}.yaml: overrides group {group!r}, expected one of "
                                 f"{', '.join(SWITCHED_GROUPS)} (groups whose options record a 'kind' leaf)")
            found[f"{group}.kind"] = str(option)

    def walk(node, prefix: str) -> None:
        for key, value in node.items():
            if isinstance(value, DictConfig):
                walk(value, f"{prefix}{key}.")
            else:
                found[f"{prefix}{key}"] = OmegaConf.to_container(OmegaConf.create({"v": value}))["v"]

    walk(OmegaConf.masked_copy(node, [k for k in node if k != "defaults"]), "")
    return found


def _default_choices(groups: tuple[str, ...]) -> dict[str, str]:
    """config.yaml's default option of each of ``groups`` (its defaults list)."""
    choices = {}
    for entry in _read("config.yaml")["defaults"]:
        if isinstance(entry, DictConfig):
            choices.update({str(k): str(v) for k, v in entry.items() if str(k) in groups})
    return choices


def switches() -> list[tuple[str, object, object]]:
    """``(override key, paper value, authors value)`` of every leaf where the two protocol files differ, in
    paper.yaml's order. Raises ValueError when the files do not set the same keys (a switch without a value on
    one side could not be switched back)."""
    paper, authors = leaves("paper"), leaves("authors")
    if set(paper) != set(authors):
        only = sorted(set(paper) ^ set(authors))
        raise ValueError(f"conf/protocol: paper.yaml and authors.yaml set different keys ({', '.join(only)}), "
                         "expected the same keys in both")
    return [(key, paper[key], authors[key]) for key in paper if not _same(paper[key], authors[key])]


def _same(a: object, b: object) -> bool:
    """Equal as settings: a bool never equals a number."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return a == b
