"""Sphinx extension: the reference pages that are generated from the code, never typed.

- ``reference/config.md``: every config key with its type, default, allowed values and meaning, from the typed
  schema (:mod:`ipp.schema`, :mod:`ipp.registry`) and the YAML files of ``ipp/conf/`` (their comments are the
  meanings).
- ``reference/records.md``: the columns of a trial's Parquet file (:data:`ipp.records.COLUMNS`, meanings from
  :func:`ipp.mission.run_mission`'s docstring) and its metadata keys, read from the code that writes them
  (:func:`ipp.trial.record_trial`'s ``meta`` dict and the functions it spreads into it).

Both are written at ``builder-inited`` (only when their text changed, so an unchanged page is not rebuilt) and are
git-ignored. ``config_page()``, ``records_page()`` and ``api_page()`` return the text, for tests/test_docs_site.py.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import json
import re
import textwrap
import typing
from importlib import resources
from pathlib import Path

from omegaconf import OmegaConf

from ipp import schema

GROUPS = ("scene", "field", "prior", "map", "sensor", "planner", "library", "protocol", "experiment")
"""Config groups documented option by option, in the pipeline's order; the last two set other groups' keys."""
GLOBAL = "# @package _global_"
_KEY_LINE = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][\w]*):(?P<value>[^#]*?)\s*(?:#\s?(?P<comment>.*))?$")
_COMMENT_LINE = re.compile(r"^(?P<indent> *)#\s?(?P<comment>.*)$")


# -- YAML comments -----------------------------------------------------------------------------------------------


def yaml_comments(text: str, prefix: str = "") -> dict[str, str]:
    """``{dotted key: its comment}`` of a YAML file: the comment after a key's value, continued by comment-only
    lines indented deeper than the key that follow it (repeated lines once). Lists of keys (``defaults``) are
    skipped; ``prefix`` goes before every key (the group of a non-global file)."""
    comments: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    last: tuple[str, int] | None = None  # the key whose comment a comment-only line continues
    for line in text.splitlines():
        match = _KEY_LINE.match(line)
        if match:
            indent = len(match["indent"])
            while stack and stack[-1][0] >= indent:
                stack.pop()
            stack.append((indent, match["key"]))
            key = prefix + ".".join(name for _, name in stack)
            last = None
            if match["comment"]:
                comments[key] = match["comment"].strip()
                last = (key, indent)
            continue
        more = _COMMENT_LINE.match(line)
        if more and last and len(more["indent"]) > last[1]:
            extra = more["comment"].strip()
            if extra and extra not in comments[last[0]]:
                comments[last[0]] += " " + extra
        else:
            last = None
    return comments


def _cell(text) -> str:
    """A Markdown table cell: one line, pipes escaped."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def _code(value) -> str:
    return f"`{_cell(value)}`"


def _default(value) -> str:
    if value is None:
        return "`null`"
    if isinstance(value, bool):
        return f"`{str(value).lower()}`"
    if value == "???":
        return "required"
    return _code(json.dumps(value, ensure_ascii=False) if isinstance(value, dict | list) else value)


def _field_default(spec: dataclasses.Field):
    if spec.default_factory is not dataclasses.MISSING:
        return spec.default_factory()
    return None if spec.default is dataclasses.MISSING else spec.default


def _allowed(spec: dataclasses.Field, hint) -> str:
    meta = dict(spec.metadata)
    if not any(meta.get(k) is not None for k in ("what", "low", "high", "above", "choices")):
        return ""
    return _cell(schema._range_text(meta, hint))


# -- the config page ---------------------------------------------------------------------------------------------


def top_level_keys() -> list[tuple[str, dataclasses.Field, object]]:
    """``(dotted key, field, type hint)`` of every key the sweep reads itself: :class:`ipp.schema.Settings`'s plain
    fields, the fields of its :data:`ipp.schema.NODES` and of :data:`ipp.schema.SWEEP_SCHEMAS`."""
    hints = typing.get_type_hints(schema.Settings)
    groups = set(GROUPS) | set(schema.SWEEP_SCHEMAS)
    keys = [(spec.name, spec, hints[spec.name]) for spec in dataclasses.fields(schema.Settings)
            if spec.name not in schema.NODES and spec.name not in groups]
    nodes = [(name, hints[name]) for name in schema.NODES] + list(schema.SWEEP_SCHEMAS.items())
    for name, node in nodes:
        keys += node_keys(node, f"{name}.")
    return keys


def node_keys(node: type, prefix: str) -> list[tuple[str, dataclasses.Field, object]]:
    """``(dotted key, field, type hint)`` of a schema dataclass's fields, a nested dataclass's fields in its place
    (``trajectory.end_constraints.min_segment_time``)."""
    hints = typing.get_type_hints(node)
    keys = []
    for spec in dataclasses.fields(node):
        if dataclasses.is_dataclass(hints[spec.name]):
            keys += node_keys(hints[spec.name], f"{prefix}{spec.name}.")
        else:
            keys.append((f"{prefix}{spec.name}", spec, hints[spec.name]))
    return keys


def option_files(group: str) -> dict[str, Path]:
    """``{option: yaml file}`` of a built-in config group (``ipp/conf/GROUP/``)."""
    folder = resources.files("ipp.conf").joinpath(group)
    return {p.name.removesuffix(".yaml"): Path(str(p)) for p in sorted(folder.iterdir(), key=lambda p: p.name)
            if p.name.endswith(".yaml")}


def _leaves(node, prefix: str = "") -> dict[str, object]:
    """``{dotted key: value}`` of the leaves of a plain nested dict (lists are leaves)."""
    found: dict[str, object] = {}
    for key, value in node.items():
        if isinstance(value, dict) and value:
            found.update(_leaves(value, f"{prefix}{key}."))
        else:
            found[f"{prefix}{key}"] = value
    return found


def option_keys(group: str, path: Path) -> tuple[str | None, dict[str, object], dict[str, str], str]:
    """``(target, {dotted key: default}, {dotted key: comment}, description)`` of one option's file. Keys are as a
    user overrides them (``planner.sigma``, ``scene.radius``); ``defaults`` and ``hydra`` are left out."""
    text = path.read_text()
    global_package = GLOBAL in text
    prefix = "" if global_package else f"{group}."
    node = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    node.pop("defaults", None)
    node.pop("hydra", None)
    leaves = _leaves(node, prefix)
    target = leaves.pop(f"{group}._target_", None)
    description = " ".join(line.lstrip("# ").strip() for line in text.splitlines()
                           if line.startswith("#") and not line.startswith(GLOBAL))
    return target, leaves, yaml_comments(text, prefix), description


def docstring_meaning(target: str | None, name: str) -> str:
    """What ``target``'s docstring (its class's and its own ``__init__``'s) says about parameter ``name`` in an
    attribute list (``fov_h_deg, fov_v_deg: full ... view``, continued on lines indented deeper); "" when it has
    no such entry (the page links the target, whose docstring says the rest)."""
    if target is None:
        return ""
    from hydra.utils import get_object

    obj = get_object(str(target))
    own_init = inspect.isclass(obj) and "__init__" in vars(obj)
    doc = "\n".join(inspect.getdoc(o) or "" for o in (obj, obj.__init__ if own_init else None) if o is not None)
    item = rf"^(?P<indent> *)(?:[\w ]*, *)?{name}(?:, *[\w ]*)?: +(?P<text>.+)$"
    lines = doc.splitlines()
    for number, line in enumerate(lines):
        found = re.match(item, line)
        if not found:
            continue
        text = [found["text"]]
        for more in lines[number + 1:]:
            if len(more) - len(more.lstrip()) <= len(found["indent"]) or not more.strip():
                break
            text.append(more.strip())
        return " ".join(text)
    return ""


def _option_types(target: str | None) -> dict[str, object]:
    if target is None:
        return {}
    node = schema.target_schema(str(target))
    return {spec.name: spec.type for spec in dataclasses.fields(node)}


def target_defaults(target: str | None) -> dict[str, object]:
    """``{parameter: its signature default}`` of every setting of ``target`` (the parameters
    :func:`ipp.schema.target_schema` types; ``"???"`` for one without a default)."""
    if target is None:
        return {}
    from hydra.utils import get_object

    obj = get_object(str(target))
    parameters = inspect.signature(obj).parameters
    factories = {spec.name: spec.default_factory for spec in dataclasses.fields(obj)
                 if spec.default_factory is not dataclasses.MISSING} if dataclasses.is_dataclass(obj) else {}
    defaults = {}
    for name in _option_types(target):
        if name in factories:  # a dataclass field's default_factory: named, not called (it may build state)
            defaults[name] = f"{getattr(factories[name], '__name__', 'factory')}()"
        else:
            default = parameters[name].default
            defaults[name] = "???" if default is inspect.Parameter.empty else default
    return defaults


def _key_type(group: str, key: str, types: dict[str, object], hints: dict[str, object]) -> str:
    leaf = key.rsplit(".", 1)[-1]
    if key == f"{group}.{leaf}" and leaf in types:
        return schema.expected(types[leaf])
    return schema.expected(hints[key]) if key in hints else "any"


def _option_section(group: str, option: str, path: Path, comments_top: dict[str, str]) -> list[str]:
    """One option's heading, description, target and table: the keys its file sets, then the target's other
    settings (their signature defaults)."""
    target, leaves, comments, description = option_keys(group, path)
    types, hints = _option_types(target), known_types()
    lines = [f"### `{group}={option}`", ""] + ([description, ""] if description else [])
    if target:
        lines += [f"Target: {{py:obj}}`{target}` (its parameters type the node: "
                  "{py:func}`ipp.schema.target_schema`).", ""]
    unset = {f"{group}.{name}": value for name, value in target_defaults(target).items()
             if f"{group}.{name}" not in leaves}
    if not leaves and not unset:
        return [*lines, "Sets no keys of its own.", ""]
    lines += ["| key | type | default | meaning |", "|---|---|---|---|"]
    for key, value in {**leaves, **unset}.items():
        leaf = key.rsplit(".", 1)[-1]
        meaning = comments.get(key) or comments_top.get(key) or docstring_meaning(target, leaf)
        if key in unset:
            meaning = f"{meaning} (not in the option's file: the target's default)".lstrip()
        lines.append(f"| `{_cell(key)}` | {_key_type(group, key, types, hints)} | {_default(value)} | "
                     f"{_cell(meaning)} |")
    return [*lines, ""]


def _group_section(group: str, comments_top: dict[str, str]) -> list[str]:
    lines = [f"## `{group}` group", ""]
    for option, path in option_files(group).items():
        lines += _option_section(group, option, path, comments_top)
    return lines


@functools.cache
def known_types() -> dict[str, object]:
    """``{dotted key: type hint}`` of every typed key: the top level's, each group option's (``sensor.noise_sim``) and
    the registries' (``planners.ipp.greedy_time``), so a preset that sets another group's key shows its type."""
    found = {key: hint for key, _, hint in top_level_keys()}
    for group in GROUPS:
        for path in option_files(group).values():
            target = option_keys(group, path)[0]
            found.update({f"{group}.{name}": hint for name, hint in _option_types(target).items()})
    for rows in registry_keys().values():
        found.update(rows)
    return found


def registry_keys() -> dict[str, list[tuple[str, object]]]:
    """``{registry node: [(dotted key, type hint)]}``: ``planners.NAME.KEY`` / ``priors.NAME.KEY`` of every built-in
    option and the shared ``all`` entry (:func:`ipp.registry.registry_schema`)."""
    from ipp import registry

    found = {}
    for group, node in schema.REGISTRIES.items():
        top = registry.registry_schema(group)
        rows = []
        for entry in dataclasses.fields(top):
            rows += [(f"{node}.{entry.name}.{spec.name}", spec.type) for spec in dataclasses.fields(entry.type)]
        found[node] = rows
    return found


def all_comments() -> dict[str, str]:
    """``{dotted key: comment}`` of conf/config.yaml, then of every group's option files (a key's first comment
    wins): ``library.spacing`` is commented in ``conf/library/shell.yaml``."""
    conf = resources.files("ipp.conf")
    comments = yaml_comments(Path(str(conf.joinpath("config.yaml"))).read_text())
    for group in GROUPS:
        for path in option_files(group).values():
            text = path.read_text()
            for key, comment in yaml_comments(text, "" if GLOBAL in text else f"{group}.").items():
                comments.setdefault(key, comment)
    return comments


def config_page() -> str:
    """The Markdown text of ``reference/config.md``."""
    comments = all_comments()
    lines = ["# Configuration keys", "",
             "Generated at build time from the typed schema ({py:mod}`ipp.schema`, {py:mod}`ipp.registry`) and the "
             "YAML files of `ipp/conf/` (the comments there are the meanings below): do not edit. Set any key as "
             "an override, `ipp sweep KEY=VALUE`; a value of the wrong type or outside its range stops the sweep "
             "before anything runs, in one line naming the key.", "",
             "## Top level (`conf/config.yaml`)", "",
             "Keys the sweep reads itself. `field.*` and `prior.*` here are merged into the chosen option's node.",
             "", "| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
    for key, spec, hint in top_level_keys():
        lines.append(f"| `{key}` | {schema.expected(hint)} | {_default(_field_default(spec))} | "
                     f"{_allowed(spec, hint)} | {_cell(comments.get(key, ''))} |")
    lines.append("")
    for group in GROUPS:
        lines += _group_section(group, comments)
    lines += ["## Per-option settings: `planners.NAME.KEY`, `priors.NAME.KEY`", "",
              "A setting of one option that composes with a sweep over options: it applies only to that option's "
              "trials (`planners.ipp.sigma=3 planner=ipp,coverage`). `planners.all.KEY` reaches every option that "
              "has KEY. Every entry is unset until an override or a protocol sets it; its default is the option's "
              "own (above).", ""]
    for node, rows in registry_keys().items():
        lines += [f"### `{node}`", "", "| key | type |", "|---|---|"]
        lines += [f"| `{key}` | {schema.expected(hint)} |" for key, hint in rows]
        lines.append("")
    return "\n".join(lines)


# -- the records page --------------------------------------------------------------------------------------------


def _clauses(text: str) -> list[str]:
    """``text`` split at the commas, semicolons and sentence ends outside parentheses and ````literals````."""
    parts, depth, literal, current = [], 0, False, ""
    for index, char in enumerate(text):
        if text.startswith("``", index) and not text.startswith("``", index - 1):
            literal = not literal
        depth += (char == "(") - (char == ")")
        ends = char in ",;" or (char == "." and text[index + 1:index + 2] in (" ", ""))
        if ends and depth == 0 and not literal:
            parts.append(current.strip())
            current = ""
        else:
            current += char
    return [p for p in [*parts, current.strip()] if p]


def column_meanings() -> dict[str, str]:
    """``{column: the clause of run_mission's docstring that names it}`` (its "Each record:" paragraph), and the
    label columns' origin (:func:`ipp.config.labels`)."""
    from ipp import config, mission

    doc = inspect.getdoc(mission.run_mission) or ""
    paragraph = " ".join(doc.split("Each record:", 1)[-1].split("\n\n", 1)[0].split())
    meanings: dict[str, str] = {}
    for clause in _clauses(paragraph):
        for names in re.findall(r"``([\w, ]+)``", clause):
            for name in names.split(","):
                meanings.setdefault(name.strip(), clause)
    label_source = inspect.getsource(config.labels)
    for name in re.findall(r'"(\w+)":', label_source):
        meanings.setdefault(name, "label of the trial, the same on every row ({py:func}`ipp.config.labels`)")
    for name in ("field", "prior", "map", "planner"):  # spread from a comprehension in labels()
        meanings.setdefault(name, "the config group's option, the same on every row ({py:func}`ipp.config.labels`)")
    return meanings


def _dict_of(function, name: str | None = None) -> ast.Dict | None:
    """The dict literal ``function`` assigns to ``name`` (or returns, when ``name`` is None)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    for node in ast.walk(tree):
        if name is None and isinstance(node, ast.Return) and isinstance(node.value, ast.Dict):
            return node.value
        if (name is not None and isinstance(node, ast.Assign) and isinstance(node.value, ast.Dict)
                and getattr(node.targets[0], "id", None) == name):
            return node.value
    return None


def _spread_sources() -> dict[str, object]:
    """What each ``**expression`` of the trial's metadata dict spreads into it: the function whose returned dict
    it is (the mission's ``meta`` is the fleet policy's, empty for one UAV)."""
    from ipp import fleet, provenance
    from ipp.map import dense

    return {"provenance(version)": provenance.provenance, "numeric_provenance()": provenance.numeric_provenance,
            "health": dense.covariance_health, "getattr(result, 'meta', {})": fleet.FleetPolicy.meta}


def metadata_keys() -> list[tuple[str, str, str]]:
    """``(key, computed as, where)`` of every key of a trial's metadata, read from :func:`ipp.trial.record_trial`'s
    ``meta`` dict and, for each ``**`` spread, the dict literal its function returns. Raises LookupError for a
    spread this page does not know (a new one must be added to :func:`_spread_sources`)."""
    from ipp import trial

    sources = _spread_sources()
    rows: list[tuple[str, str, str]] = []

    def walk(literal: ast.Dict, where: str) -> None:
        for key, value in zip(literal.keys, literal.values, strict=True):
            expression = ast.unparse(value)
            if key is not None:
                rows.append((ast.literal_eval(key), expression, where))
                continue
            if expression not in sources:
                raise LookupError(f"metadata spread **{expression} in {where}: not in docs/_ext/ipp_reference.py's "
                                  "_spread_sources")
            function = sources[expression]
            walk(_dict_of(function), f"{function.__module__}.{function.__qualname__}")

    walk(_dict_of(trial.record_trial, "meta"), "ipp.trial.record_trial")
    return rows


def records_page() -> str:
    """The Markdown text of ``reference/records.md``."""
    from ipp import records

    meanings = column_meanings()
    lines = ["# Records schema", "",
             "Generated at build time from the code that writes the records ({py:mod}`ipp.records`, "
             "{py:func}`ipp.trial.record_trial`, {py:mod}`ipp.provenance`): do not edit.", "",
             "A results folder holds one Parquet file per trial, "
             "`<experiment>-<scene>-<field>-<prior>-<planner>-seed<s>-trial<i>-<confighash>.parquet`; "
             "`pandas.read_parquet(results_dir)` loads a whole sweep as one table. The folder's layout:", "",
             "```text", textwrap.dedent(records.__doc__.split("::", 1)[1].split("\n\n")[1]).strip("\n"), "```", "",
             "## Columns (one row per image)", "",
             "| column | meaning |", "|---|---|"]
    lines += [f"| `{name}` | {_cell(meanings.get(name, ''))} |" for name in records.COLUMNS]
    lines += ["", f"## Metadata (the Parquet schema's key `{records.META_KEY.decode()}`, JSON)", "",
              f"Read it with {{py:func}}`ipp.records.read_metadata`. The key `{records.DIGEST_KEY.decode()}` holds a "
              "SHA-256 over the schema and the other metadata ({py:func}`ipp.records.is_complete` checks it). "
              "\"Where\" is the function whose dict the key comes from; the fleet's keys appear only when the "
              "trial flew a fleet or learned.", "",
              "| key | computed as | where |", "|---|---|---|"]
    lines += [f"| `{key}` | {_code(expression)} | {{py:func}}`{where}` |" for key, expression, where in metadata_keys()]
    lines.append("")
    return "\n".join(lines)


# -- docstrings ---------------------------------------------------------------------------------------------------


_PROTECTED = re.compile(r"``.+?``|:[\w:]+:`[^`]+`|`[^`]+`_?|\*\*[^*]+\*\*")
_PLAIN = [(re.compile(r"\|"), r"\|"),  # |V| is a size in our docstrings, never a substitution
          (re.compile(r"(?<![*\\])\*(?!\*)"), r"\*"),  # a product, a wildcard: never emphasis
          (re.compile(r"(?<=\w)_(?=\W|$)"), r"\_")]  # mean_ (of mean_KKK): never a link target


def plain_symbols(line: str) -> str:
    """``line`` with ``|``, single ``*`` and a word's trailing ``_`` escaped outside literals, roles and bold: the
    docstrings write sizes |V|, products and column prefixes with them, which reST would read as markup."""
    out, start = [], 0
    for match in _PROTECTED.finditer(line):
        out.append(_escape(line[start:match.start()]))
        out.append(match.group())
        start = match.end()
        if match.group().startswith("``") and re.match(r"[^\s.,;:!?)\]'\"/-]", line[start:start + 1]):
            out.append("\\ ")  # ``root``ᵀ: an inline literal must end before a word character
    out.append(_escape(line[start:]))
    return "".join(out)


def _escape(text: str) -> str:
    for pattern, replacement in _PLAIN:
        text = pattern.sub(replacement, text)
    return text


def separate_lists(lines: list[str]) -> None:
    """Blank lines, in place, around a ``- `` bullet list that directly follows or precedes a paragraph line at its
    indent (a docstring's "with\\n- item\\n- item\\nNext sentence", which reST reads as a paragraph with an
    unexpected indented block)."""
    index, list_indent = 0, None  # the indent of the bullet list the previous line belongs to
    while index < len(lines):
        line = lines[index]
        indent = len(line) - len(line.lstrip())
        bullet = line.lstrip().startswith("- ")
        if not line.strip():
            list_indent = None
        elif bullet and list_indent is None:
            if index and lines[index - 1].strip():
                lines.insert(index, "")
                index += 1
            list_indent = indent
        elif list_indent is not None and indent <= list_indent and not (bullet and indent == list_indent):
            lines.insert(index, "")
            index += 1
            list_indent = None
            continue
        index += 1


def escape_docstring(app, what, name, obj, options, lines) -> None:
    """autodoc-process-docstring: :func:`separate_lists`, then :func:`plain_symbols` on every line outside ``::``
    literal blocks; a paragraph ending in one ``:`` before an indented block (a folder layout) gets ``::``, so the
    block stays literal."""
    separate_lists(lines)
    for index, line in enumerate(lines[:-2]):
        if line.rstrip().endswith(":") and not line.rstrip().endswith("::") and not lines[index + 1].strip():
            indent = len(line) - len(line.lstrip())
            following = lines[index + 2]
            if following.strip() and len(following) - len(following.lstrip()) > indent:
                lines[index] = line.rstrip() + ":"
    literal_indent = None
    for index, line in enumerate(lines):
        indent = len(line) - len(line.lstrip())
        if literal_indent is not None and (not line.strip() or indent > literal_indent):
            continue
        literal_indent = indent if line.rstrip().endswith("::") else None
        lines[index] = plain_symbols(line)


# -- Sphinx ------------------------------------------------------------------------------------------------------


API_PACKAGES = ("ipp", "ipp_analysis")
"""Packages whose public modules (no ``_``-prefixed part) the API page documents with autodoc."""


def public_modules() -> list[str]:
    """Every public module of :data:`API_PACKAGES`, sorted (``__main__`` and ``_private`` ones left out)."""
    import importlib
    import pkgutil

    names = []
    for package in API_PACKAGES:
        root = importlib.import_module(package)
        names.append(package)
        names += [info.name for info in pkgutil.walk_packages(root.__path__, f"{package}.")
                  if not any(part.startswith("_") for part in info.name.split(".")) and info.name != "ipp.conf"]
    return sorted(names)


def api_page() -> str:
    """The Markdown text of ``reference/api.md``: one autodoc ``automodule`` per public module."""
    lines = ["# API", "", "Generated at build time: one section per public module of `ipp` and of the analysis "
             "(`ipp_analysis`, importable as `analysis` from the repository root), from the docstrings.", ""]
    for name in public_modules():
        lines += [f"## `{name}`", "", "```{eval-rst}", f".. automodule:: {name}", "```", ""]
    return "\n".join(lines)


def results_page(srcdir: Path) -> str:
    """The Markdown text of ``results-pages.md``: a toctree of the pages ``ipp docs-results`` generated into
    ``docs/results/`` from result folders (none in a fresh clone before it ran: then a line saying so)."""
    found = sorted(p.stem for p in (Path(srcdir) / "results").glob("*.md"))
    lines = ["# Results", "", "Generated from result folders (tables, claims, figures, the command, commit, packages, "
             "machine and wall time of the run that made them); no number on these pages is typed by hand.", ""]
    if not found:
        return "\n".join([*lines, "No results pages yet: the results command writes them into `docs/results/`.", ""])
    ordered = sorted(found, key=lambda stem: (stem != "index", stem))
    return "\n".join([*lines, "```{toctree}", ":maxdepth: 1", "", *(f"results/{stem}" for stem in ordered), "```", ""])


PAGES = {"reference/config.md": config_page, "reference/records.md": records_page, "reference/api.md": api_page}


def write_pages(app) -> None:
    """Write each generated page into the source folder, atomically and only if its text changed."""
    from ipp_analysis.cli import write_atomic

    pages = {**PAGES, "results-pages.md": lambda: results_page(app.srcdir)}
    for name, make in pages.items():
        path = Path(app.srcdir) / name
        text = make()
        if not path.exists() or path.read_text() != text:
            write_atomic(path, text)


def setup(app):
    app.connect("builder-inited", write_pages)
    app.connect("autodoc-process-docstring", escape_docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
