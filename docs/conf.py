"""Sphinx configuration of the jitter-cosim documentation (``make docs``).

Sphinx because the API pages are rendered from the NumPy-style docstrings by autodoc + numpydoc (as
python-control does), cross references are checked (``nitpicky``) and ``-W`` turns every warning into
an error; MyST-NB reads the Markdown pages and executes the tutorial notebook without pandoc.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

import cosim  # noqa: E402

project = "jitter-cosim"
author = "jitter-cosim contributors"
release = version = cosim.__version__

extensions = [
    "sphinx.ext.autodoc",
    "numpydoc",
    "myst_nb",
    "scenario_keys",  # docs/_ext/scenario_keys.py: the scenario reference, from the validator's tables
]
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints"]
root_doc = "index"

# MyST: heading anchors so pages can link to sections, and $...$ maths
myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

# the tutorial notebook runs on every build (it is committed without outputs); a failing cell fails the
# build; the kernel is this interpreter (`make docs` registers nothing globally)
# (COSIM_DOCS_EXECUTE=off skips it while editing pages; `make docs` and CI always execute)
nb_execution_mode = os.environ.get("COSIM_DOCS_EXECUTE", "force")
nb_execution_timeout = 600
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_kernel_rgx_aliases = {".*": "python3"}
nb_merge_streams = True

# API pages: numpydoc renders the sections; autodoc documents the members we list by hand
autodoc_member_order = "bysource"
autodoc_typehints = "none"          # the Parameters section carries the types, in words
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "furo"
html_title = "jitter-cosim"
html_static_path = ["_static"]
html_css_files = ["wide.css"]
html_show_sourcelink = False
