"""Sphinx configuration of the MRobot co-simulation documentation (`make docs`).

The pages are Markdown (MyST); the manual's text is the README's and cosim/README.md's, included by
section, so the site and the repository's front page cannot drift apart. Generated at build time
(docs/_ext/generated_pages.py, into docs/_generated/, git-ignored): a page per FMU from its
variables.toml, the draw_m system's table, and the notebooks executed from their own folder with
their plots. Warnings are errors (`sphinx-build -W`)."""

import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))  # the checkout's cosim and models_src, for autodoc and the pages
sys.path.insert(0, str(DOCS / "_ext"))

project = "MRobot co-simulation"
author = "the MRobot co-simulation developers"
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "generated_pages"]
exclude_patterns = ["_build", "_ext", "Thumbs.db", ".DS_Store"]
html_theme = "alabaster"
html_title = project

# The notebooks are executed by generated_pages (from analysis/, as a reader runs them); myst-nb
# renders the outputs they come back with.
nb_execution_mode = "off"
myst_heading_anchors = 3
# The README's sections start at level 2 or 3 under a page's own title.
suppress_warnings = ["myst.header"]

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "undoc-members": False}
autodoc_typehints = "description"
