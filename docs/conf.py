"""Sphinx configuration of shadecmp's documentation (``sphinx-build -W -b html docs docs/_build/html``).

Markdown pages through MyST, the API reference from the docstrings (autodoc, numpy style
through napoleon), the furo theme. Offline: no intersphinx, nothing fetched.
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import version as _version

sys.path.insert(0, os.path.abspath(".."))

project = "shadecmp"
author = "the shadecmp authors"
copyright = "2026, the shadecmp authors"
release = _version("shadecmp")
version = release

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True}
napoleon_numpy_docstring = True
napoleon_google_docstring = False
napoleon_use_rtype = False

html_theme = "furo"
html_title = f"shadecmp {release}"
html_static_path = []

# The docstrings are written to be read as plain text too: |x| is an absolute value there,
# not a reStructuredText substitution. Escape every pipe of a line that is not a table row.
napoleon_use_ivar = True          # dataclass fields as :ivar: fields, not second descriptions
suppress_warnings = ["ref.python"]  # "more than one target" for a field name (``seconds``) in several classes


def _plain_pipes(app, what, name, obj, options, lines):
    for i, line in enumerate(lines):
        row = line.strip()
        if "|" in line and not (row.startswith("|") and row.endswith("|") and row.count("|") >= 3):
            lines[i] = line.replace("|", r"\|")


def setup(app):
    app.connect("autodoc-process-docstring", _plain_pipes)
