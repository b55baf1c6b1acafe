"""Sphinx configuration of the wncs-mj documentation site.

Build (what ``.ci/run`` does, warnings as errors):

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Extensions and what each is for: ``myst_parser`` reads the Markdown pages;
``sphinx.ext.autodoc`` + ``sphinx.ext.napoleon`` render the API reference from the
docstrings (they are Google style, ``Args:`` / ``Attributes:``, which napoleon reads;
numpydoc reads only the numpy style); ``sphinx_gallery`` runs every script of
``examples/`` and puts its output on its page; ``pydata_sphinx_theme`` is the theme of
numpy, scipy and python-control.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "disable")
os.environ.setdefault("MPLBACKEND", "Agg")

project = "wncs-mj"
author = "the wncs-mj developers"
copyright = "2026, the wncs-mj developers"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "sphinx_gallery.gen_gallery",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "outside_plants", "results/**/_evaluations"]
myst_heading_anchors = 3
myst_enable_extensions = ["colon_fence"]

html_theme = "pydata_sphinx_theme"
html_title = "wncs-mj"
html_theme_options = {"navigation_depth": 2, "show_toc_level": 2}
html_static_path: list[str] = []

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_ivar = True

sys.path.insert(0, str(Path(__file__).resolve().parent))  # gallery_argv, schema_page

import schema_page  # noqa: E402

schema_page.write(Path(__file__).resolve().parent / "schema.md")  # generated from the code's own lists

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r".*\.py",  # run every example (not only plot_*.py)
    "ignore_pattern": r"__init__\.py",
    "download_all_examples": False,
    "plot_gallery": "True",
    "reset_argv": "gallery_argv.example_argv",
    "abort_on_example_error": True,
    "capture_repr": (),
    "min_reported_time": 1e9,
}

_LITERAL = re.compile(r"(``.*?``)")


def _escape_bars(app: object, what: str, name: str, obj: object, options: object, lines: list[str]) -> None:
    """The docstrings write magnitudes as ``|h|^2`` and ``|x - x0|``, which reStructuredText
    reads as substitutions: escape each ``|`` outside double-backtick literals (table rows,
    which start with ``|`` or ``+``, are left alone)."""
    for i, line in enumerate(lines):
        if line.lstrip().startswith(("|", "+")):
            continue
        parts = _LITERAL.split(line)
        lines[i] = "".join(p if p.startswith("``") else p.replace("|", "\\|") for p in parts)


def setup(app: object) -> None:
    app.connect("autodoc-process-docstring", _escape_bars)  # type: ignore[attr-defined]

