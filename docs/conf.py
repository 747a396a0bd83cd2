"""Sphinx configuration of the dracon docs.

Why Sphinx (with MyST for Markdown pages and numpydoc for the API page):
dracon's docstrings are numpydoc already, so the API reference comes from
them unchanged; Sphinx checks every cross-reference and, run with ``-W``,
fails on any warning; and a small local extension (``_ext/dracon_docs.py``)
generates the design-file and CLI references from the code at build time.
MyST keeps the pages readable as plain Markdown in the repository. The
equations are LaTeX, rendered by MathJax; the ``sphinx-mathjax-offline``
extension (PyPI) copies MathJax 3 (its tex-chtml component and fonts) into
``_static/mathjax`` and points Sphinx's ``mathjax_path`` there, so the built
pages render their equations without a network (Sphinx alone would load
MathJax from a CDN, and offline the equations would show as LaTeX source).

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html``.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

project = "dracon"
author = "the dracon developers"
copyright = "dracon developers, BSD-3-Clause"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx-mathjax-offline",  # MathJax from _static/, not a CDN (see above)
    "numpydoc",
    "dracon_docs",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}  # .rst: numpydoc loads autosummary, which insists
root_doc = "index"
exclude_patterns = ["_build", "README.md", "tutorial/*.toml"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3

numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_validation_checks = set()
autodoc_member_order = "bysource"

html_theme = "alabaster"
html_theme_options = {"page_width": "1200px", "body_max_width": "none"}
html_static_path = []
html_title = "dracon"
# The docs' pages are self-contained; no "view source" links to a web host.
html_show_sourcelink = False
html_copy_source = False
