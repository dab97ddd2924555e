"""Sphinx configuration of the ipp docs: MyST Markdown pages, autodoc API, generated reference pages.

Built offline with warnings as errors: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``
(no intersphinx, nothing fetched). ``_ext/ipp_reference.py`` writes ``reference/config.md`` and
``reference/records.md`` from the code at every build.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "_ext"))

project = "ipp"
author = "the ipp developers"
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "ipp_reference"]
source_suffix = {".md": "markdown"}
myst_heading_anchors = 3
exclude_patterns = ["_build"]
# ipp.planners re-exports World, Objective, ... from its modules: a short name in a docstring matches both.
suppress_warnings = ["ref.python"]
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": True}
autodoc_member_order = "bysource"
napoleon_use_ivar = True  # "Attributes:" as fields: autodoc documents dataclass fields as members already
autodoc_typehints = "description"
html_theme = "alabaster"
html_static_path = []
