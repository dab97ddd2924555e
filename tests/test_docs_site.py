"""The docs site (docs/, issue 26): its generated reference pages (docs/_ext/ipp_reference.py) against the code
they describe, enumerated here independently of the generator (OmegaConf's view of the typed schema, the YAML
files themselves, a real trial's Parquet file), and the real offline Sphinx build with warnings as errors (slow).

No key list is typed here: a key added to ipp/schema.py, a registry or a conf/ file must appear on the page by
itself."""

from __future__ import annotations

import dataclasses
import importlib
import os
import pkgutil
import re
import subprocess
import sys
import typing

import pyarrow.parquet as pq
import pytest
from _tiny_sweep import ROOT, tiny_sweep
from omegaconf import OmegaConf

from ipp import registry, schema

sys.path.insert(0, str(ROOT / "docs" / "_ext"))
import ipp_reference as ref  # noqa: E402  (docs/_ext is no package: Sphinx puts it on sys.path the same way)

CONF = ROOT / "ipp" / "conf"


def _flat(node, prefix: str = "") -> list[str]:
    """Dotted keys of the leaves of a nested dict (an empty dict is a leaf)."""
    keys = []
    for key, value in node.items():
        if isinstance(value, dict) and value:
            keys += _flat(value, f"{prefix}{key}.")
        else:
            keys.append(f"{prefix}{key}")
    return keys


def _structured_keys(node_schema, prefix: str = "") -> list[str]:
    return _flat(OmegaConf.to_container(OmegaConf.structured(node_schema), resolve=False), prefix)


def schema_keys() -> set[str]:
    """Every key a user can set, enumerated without the generator: the typed top level (nested nodes flattened by
    OmegaConf), the sweep-read keys of groups, the registries' ``planners.NAME.KEY``, and for every option file of
    every group the keys it sets and its target's typed parameters."""
    groups = {p.name for p in CONF.iterdir() if p.is_dir()}  # a group's keys come from its option files below
    keys = {key for key in _structured_keys(schema.Settings) if key.split(".")[0] not in groups}
    for group, node in schema.SWEEP_SCHEMAS.items():
        keys |= set(_structured_keys(node, f"{group}."))
    for group, node in schema.REGISTRIES.items():
        top = registry.registry_schema(group)
        for entry in dataclasses.fields(top):
            keys |= {f"{node}.{entry.name}.{spec.name}" for spec in dataclasses.fields(entry.type)}
    for folder in sorted(p for p in CONF.iterdir() if p.is_dir() and p.name != "hydra"):
        for path in sorted(folder.glob("*.yaml")):
            text = path.read_text()
            body = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
            body.pop("defaults", None)
            body.pop("hydra", None)
            prefix = "" if "# @package _global_" in text else f"{folder.name}."
            found = set(_flat(body, prefix))
            target_key = f"{folder.name}._target_"  # a global-package option (scene=...) sets scene._target_
            target = OmegaConf.select(OmegaConf.create(body), target_key[len(prefix):]) if target_key in found else None
            keys |= found - {target_key}
            if target:
                keys |= {f"{folder.name}.{spec.name}" for spec in dataclasses.fields(schema.target_schema(target))}
    return keys


@pytest.fixture(scope="module")
def config_page() -> str:
    return ref.config_page()


def _rows(page: str) -> dict[str, list[list[str]]]:
    """``{key: [its table rows' cells]}`` of a generated page (first cell a backquoted key)."""
    rows: dict[str, list[list[str]]] = {}
    for line in page.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if cells and cells[0].startswith("`") and cells[0].endswith("`"):
            rows.setdefault(cells[0].strip("`"), []).append(cells)
    return rows


def test_every_schema_key_is_on_the_config_page(config_page):
    keys = schema_keys()
    assert len(keys) > 100, f"only {len(keys)} keys enumerated: the enumeration itself is broken"
    missing = sorted(keys - set(_rows(config_page)))
    assert not missing, f"config keys missing from docs/reference/config.md: {missing}"


def test_top_level_rows_carry_the_schema_type_default_and_range(config_page):
    """Every typed top-level key's row: the type text and default the schema declares, its range text when it has
    one, and the comment conf/config.yaml gives it (compared against the YAML's own line, parsed here)."""
    rows = _rows(config_page)
    config_text = (CONF / "config.yaml").read_text()
    hints = typing.get_type_hints(schema.Settings)
    groups = {p.name for p in CONF.iterdir() if p.is_dir()}
    for spec in dataclasses.fields(schema.Settings):
        if spec.name in schema.NODES or spec.name in groups or dataclasses.is_dataclass(hints[spec.name]):
            continue
        row = rows[spec.name][0]
        assert row[1] == schema.expected(hints[spec.name]), spec.name
        default = spec.default_factory() if spec.default_factory is not dataclasses.MISSING else spec.default
        assert row[2] in (f"`{default}`", f"`{str(default).lower()}`", "`null`", "required") or row[2].startswith(
            "`["), (spec.name, row[2], default)
        if spec.metadata.get("choices"):
            assert all(str(choice) in row[3] for choice in spec.metadata["choices"]), (spec.name, row[3])
        line = re.search(rf"^{re.escape(spec.name)}:[^#\n]*#\s?(.*)$", config_text, re.M)
        if line:
            assert row[4].startswith(line[1].strip().replace("|", "\\|")), (spec.name, row[4], line[1])


def test_node_rows_hand_case(config_page):
    """One key by hand: ``geodesic.method`` is a string defaulting to auto with the choices of ipp.geodesic."""
    from ipp.geodesic import METHODS

    row = _rows(config_page)["geodesic.method"][0]
    assert row[1] == "a string" and row[2] == "`auto`"
    assert all(method in row[3] for method in METHODS)
    assert "exact (MMP)" in row[4]


def test_yaml_comments_hand_case():
    text = ("defaults:\n  - a: b   # not a key\n"
            "top:          # the node\n"
            "  inner: 3    # first part\n"
            "              # second part\n"
            "              # second part\n"
            "  bare: 1\n"
            "  # a comment for nobody\n"
            "other: x # o\n")
    assert ref.yaml_comments(text, "g.") == {"g.top": "the node", "g.top.inner": "first part second part",
                                             "g.other": "o"}


def test_unset_target_parameters_are_listed_with_their_signature_default(config_page):
    """A target parameter its option file does not set (``map=lowrank``'s ``patches``) is still a key: listed with
    the default of the target's signature."""
    import inspect

    from ipp.map.lowrank import LowRankMap  # noqa: F401  (the import the target path names must work)

    path = CONF / "map" / "lowrank.yaml"
    target = OmegaConf.load(path)["_target_"]
    defaults = ref.target_defaults(target)
    from hydra.utils import get_object

    signature = inspect.signature(get_object(target)).parameters
    for name, value in defaults.items():
        if signature[name].default is not inspect.Parameter.empty and not callable(value):
            assert value == signature[name].default, name
    assert set(defaults) == {spec.name for spec in dataclasses.fields(schema.target_schema(target))}


@pytest.fixture(scope="module")
def records_page() -> str:
    return ref.records_page()


def test_records_page_names_every_column_and_metadata_key_of_a_real_trial(tmp_path_factory, records_page):
    """The page against a Parquet file the tiny real sweep wrote: every column and every top-level metadata key."""
    from ipp import records

    files = sorted((tiny_sweep(tmp_path_factory) / "results").glob("*.parquet"))
    assert files
    rows = _rows(records_page)
    columns = pq.read_schema(files[0]).names
    assert set(records.COLUMNS) <= set(columns)
    assert not [c for c in records.COLUMNS if c not in rows]
    meta = records.read_metadata(files[0])
    missing = sorted(key for key in meta if key not in rows)
    assert not missing, f"metadata keys of a real trial missing from docs/reference/records.md: {missing}"
    described = [c for c in records.COLUMNS if rows[c][0][1]]
    assert len(described) == len(records.COLUMNS), "every column has a meaning"


def test_api_page_documents_every_public_module():
    """One automodule per public module, enumerated here from the installed packages' files."""
    page = ref.api_page()
    documented = set(re.findall(r"^\.\. automodule:: (\S+)$", page, re.M))
    expected = set(ref.API_PACKAGES)
    for package in ref.API_PACKAGES:
        root = importlib.import_module(package)
        expected |= {m.name for m in pkgutil.walk_packages(root.__path__, f"{package}.")
                     if not any(part.startswith("_") for part in m.name.split("."))}
    assert documented == expected - {"ipp.conf"}


def test_results_page_without_and_with_results(tmp_path):
    """docs/results/ absent (a fresh clone): a page saying so, no toctree; present: index first, then the rest."""
    assert "toctree" not in ref.results_page(tmp_path)
    (tmp_path / "results").mkdir()
    for stem in ("fig5", "index", "fig4"):
        (tmp_path / "results" / f"{stem}.md").write_text(f"# {stem}\n")
    page = ref.results_page(tmp_path)
    assert page.split("```{toctree}")[1].split("```")[0].split() == [":maxdepth:", "1", "results/index",
                                                                     "results/fig4", "results/fig5"]


def test_separate_lists_hand_cases():
    cases = [(["with", "- a", "  more", "- b", "end"], ["with", "", "- a", "  more", "- b", "", "end"]),
             (["", "- a", "- b", ""], ["", "- a", "- b", ""]),
             (["x", "- a", "- b"], ["x", "", "- a", "- b"]),
             (["- a", "- b", "c", "- d"], ["- a", "- b", "", "c", "", "- d"])]
    for lines, expected in cases:
        ref.separate_lists(lines)
        assert lines == expected


def test_plain_symbols_hand_cases():
    assert ref.plain_symbols("a |V| by |V| matrix") == r"a \|V\| by \|V\| matrix"
    assert ref.plain_symbols("a*b and ``x*y`` and **bold**") == r"a\*b and ``x*y`` and **bold**"
    assert ref.plain_symbols("the mean_ columns, :func:`f_`") == r"the mean\_ columns, :func:`f_`"
    assert ref.plain_symbols("``root``ᵀ") == "``root``\\ ᵀ"


def test_write_pages_writes_only_changed_pages(tmp_path, monkeypatch):
    """Pages are written into the source folder (atomically, no temporary left) and an unchanged page keeps its
    modification time (Sphinx would rebuild it otherwise)."""
    monkeypatch.setattr(ref, "PAGES", {"reference/one.md": lambda: "# one\n"})
    app = type("App", (), {"srcdir": str(tmp_path)})()
    ref.write_pages(app)
    page = tmp_path / "reference" / "one.md"
    assert page.read_text() == "# one\n" and (tmp_path / "results-pages.md").exists()
    before = page.stat().st_mtime_ns
    ref.write_pages(app)
    assert page.stat().st_mtime_ns == before
    assert not list(tmp_path.rglob("*.tmp"))


@pytest.mark.slow
def test_sphinx_builds_offline_with_warnings_as_errors(tmp_path):
    """The real build CI runs (about 80 s): -W turns any docutils/autodoc/MyST warning into a failure; every page
    of the toctrees is built, the generated reference pages among them."""
    try:
        import myst_parser  # noqa: F401
        import sphinx  # noqa: F401
    except ImportError as missing:  # a skip, unless CI asks for the build (.ci/run sets IPP_REQUIRE_DOCS=1)
        message = f"{missing.name} missing: pip install '.[docs]' to build the docs"
        if os.environ.get("IPP_REQUIRE_DOCS") == "1":
            pytest.fail(message)
        pytest.skip(message)
    out = tmp_path / "html"
    done = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           str(ROOT / "docs"), str(out)], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-5000:]
    for page in ("index", "concepts", "reference/config", "reference/records", "reference/api",
                 "design/differences", "results-pages"):
        assert (out / f"{page}.html").exists(), page
    assert "planners.all.max_range" in (out / "reference" / "config.html").read_text()
