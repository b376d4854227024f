"""Sphinx configuration of the sb3-qtransformer documentation (built with warnings as errors in CI)."""

import importlib.metadata

project = "sb3-qtransformer"
author = "the sb3-qtransformer developers"
release = importlib.metadata.version("sb3-qtransformer")
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.mathjax"]
source_suffix = {".md": "markdown"}
myst_enable_extensions = ["dollarmath", "colon_fence"]
exclude_patterns = ["_build"]
html_theme = "furo"
html_title = f"sb3-qtransformer {release}"
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # the docstrings say the types; SB3's aliases do not all resolve
nitpicky = False
suppress_warnings = ["myst.header"]
