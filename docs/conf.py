"""Sphinx configuration: the API reference from the docstrings (autodoc + napoleon, NumPy style), the guide and
the tutorials in Markdown (MyST). ``make docs`` builds it with warnings as errors."""

project = "crocas"
author = "the crocas developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "tutorials/*.py"]
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "none"            # signatures as written; the docstrings state shapes and types
napoleon_google_docstring = False     # one style: NumPy's
napoleon_numpy_docstring = True
html_theme = "alabaster"
html_title = "crocas"
suppress_warnings = ["myst.header"]
