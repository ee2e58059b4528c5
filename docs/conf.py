"""Sphinx configuration of the API reference: `make docs` writes build/docs/index.html."""

project = "sgi-drake"
author = "the sgi-drake authors"
extensions = ["sphinx.ext.autodoc", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
root_doc = "index"
html_theme = "alabaster"
html_title = "sgi-drake"
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
myst_heading_anchors = 3
# The pages link to files of the repository (schemas, benchmarks, scenarios) that are not
# pages of the reference: those links are kept as they are, not resolved.
suppress_warnings = ["myst.xref_missing"]
# Type hints name ``object`` where a pydrake object is meant; the Python domain then finds
# attributes called ``object`` too. Those hints are not links worth making.
suppress_warnings += ["ref.python"]
