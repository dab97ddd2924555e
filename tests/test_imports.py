"""The import graph of ``ipp/`` and ``analysis/``: no circles, and no module over :data:`MAX_LINES` lines.

The graph is read from the source with :mod:`ast` (nothing is imported). Every import statement counts,
wherever it stands: at module level, inside a function, and under ``if TYPE_CHECKING:``. A lazy import that
dodges a circle at run time, or one kept for annotations only, still makes each module's meaning depend on
the other's: it is a circle in the design, which is what these tests guard (issue 25 item 4). Edges:

- ``import a.b.c`` and ``from a.b import c`` (``c`` a submodule) → ``a.b.c``;
- ``from a.b import name`` (``name`` defined in ``a/b/__init__.py``) → ``a.b``;
- relative imports are resolved against the importing module's package;
- the implicit import of a parent package (``import a.b.c`` runs ``a/b/__init__.py``) is not an edge: a
  package's ``__init__`` importing its submodules, and those importing each other, is no circle.

Only edges between modules of the two trees are kept (numpy, trimesh, … are leaves).
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[1]
TREES = ("ipp", "analysis")
MAX_LINES = 450
"""The longest a module may be (issue 25 item 4: "every module under ~450 lines")."""


def module_files(root: Path, trees=TREES) -> dict[str, Path]:
    """Dotted module name → source file, for every ``.py`` under ``root/<tree>`` (a package's
    ``__init__.py`` is the package's own name)."""
    modules = {}
    for tree in trees:
        for path in sorted((root / tree).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join(parts)] = path
    return modules


def _base(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module an ``ImportFrom`` names (``from ..x import y`` in ``a.b.c`` → ``a.x``)."""
    if node.level == 0:
        return node.module
    package = module.split(".") if is_package else module.split(".")[:-1]
    if node.level - 1 > len(package) - 1:
        raise ValueError(f"{module}: relative import of level {node.level} goes above its top package")
    anchor = package[: len(package) - (node.level - 1)]
    return ".".join(anchor + ([node.module] if node.module else []))


def imports_of(module: str, path: Path, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``module`` (source ``path``) imports anywhere in its body."""
    is_package = path.name == "__init__.py"
    targets = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _base(module, is_package, node)
            for alias in node.names:
                submodule = f"{base}.{alias.name}"
                targets.add(submodule if submodule in known else base)
    return {target for target in targets if target in known and target != module}


def import_graph(root: Path = ROOT, trees=TREES) -> nx.DiGraph:
    """The directed graph module → imported module over ``root/<trees>``."""
    files = module_files(root, trees)
    graph = nx.DiGraph()
    graph.add_nodes_from(files)
    for module, path in files.items():
        graph.add_edges_from((module, target) for target in imports_of(module, path, set(files)))
    return graph


def circles(graph: nx.DiGraph) -> list[list[str]]:
    """Every elementary cycle of ``graph``, each rotated to start at its smallest name, sorted."""
    found = []
    for cycle in nx.simple_cycles(graph):
        start = cycle.index(min(cycle))
        found.append(cycle[start:] + cycle[:start])
    return sorted(found)


def describe(cycles: list[list[str]]) -> str:
    return "\n".join(" → ".join([*cycle, cycle[0]]) for cycle in cycles)


def test_no_import_circles():
    found = circles(import_graph())
    assert not found, f"{len(found)} import circle(s):\n{describe(found)}"


def test_modules_at_most_max_lines():
    long = {name: n for name, path in module_files(ROOT).items()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: " + ", ".join(f"{k} ({v})" for k, v in sorted(long.items()))


def _write(root: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def test_graph_reader_on_a_package_with_known_edges(tmp_path):
    """The reader against a hand-made package whose every edge is known: relative imports of both levels,
    ``from pkg import submodule`` vs ``from pkg import name``, a function-level import, a TYPE_CHECKING
    import, an outside library, and the parent package not counted."""
    _write(tmp_path, {
        "pkg/__init__.py": "from pkg.a import A\nVALUE = 1\n",
        "pkg/a.py": "import numpy\nfrom . import b\nA = 1\n",
        "pkg/b.py": "def f():\n    from .sub.c import C\n    return C\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..d import D\nC = 1\n",
        "pkg/d.py": "from pkg import VALUE\nimport pkg.sub\n",
        "other/__init__.py": "",
        "other/e.py": "import pkg.sub.c as c\nfrom pkg import a, VALUE\n",
    })
    graph = import_graph(tmp_path, ("pkg", "other"))
    assert set(graph.edges) == {
        ("pkg", "pkg.a"), ("pkg.a", "pkg.b"), ("pkg.b", "pkg.sub.c"), ("pkg.sub.c", "pkg.d"),
        ("pkg.d", "pkg"), ("pkg.d", "pkg.sub"), ("other.e", "pkg.sub.c"), ("other.e", "pkg.a"), ("other.e", "pkg"),
    }
    assert circles(graph) == [["pkg", "pkg.a", "pkg.b", "pkg.sub.c", "pkg.d"]]
    assert describe(circles(graph)) == "pkg → pkg.a → pkg.b → pkg.sub.c → pkg.d → pkg"


def test_relative_import_above_the_top_package_is_an_error(tmp_path):
    _write(tmp_path, {"pkg/__init__.py": "", "pkg/a.py": "from ... import x\n"})
    with pytest.raises(ValueError, match="pkg.a: relative import of level 3"):
        import_graph(tmp_path, ("pkg",))
