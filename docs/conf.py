"""Sphinx configuration of tracer's manual: the Markdown pages of docs/
(MyST) and an API reference from the docstrings (autodoc).

    .venv/bin/pip install -e .[docs] && .venv/bin/sphinx-build docs out/docs
"""
project = "tracer"
extensions = ["myst_parser", "sphinx.ext.autodoc"]
source_suffix = {".md": "markdown"}
exclude_patterns = ["_build"]
myst_heading_anchors = 3
autodoc_member_order = "bysource"
html_theme = "alabaster"
