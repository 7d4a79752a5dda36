"""Sphinx configuration of the quadrs documentation (``make docs`` builds it, warnings as errors)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

# The gallery runs the examples at small sizes unless told otherwise (QUADRS_GALLERY_SMALL=0).
os.environ.setdefault("QUADRS_GALLERY_SMALL", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import quadrs  # noqa: E402

project = "quadrs"
author = "the quadrs developers"
copyright = "the quadrs developers"
release = quadrs.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "quadrs_docs",  # docs/_ext/quadrs_docs.py: MathJax served from the build, README sections
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.json", "auto_examples/*.md5", "sg_execution_times.rst"]
templates_path = ["_templates"]

# -- Markdown (MyST) ------------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
myst_ref_domains = ["std"]  # README links like [Errata](#errata) go to labels, not to functions

# -- API reference --------------------------------------------------------------------------------
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": False}
autodoc_typehints = "none"          # numpydoc shows the documented types; signatures stay short
numpydoc_show_class_members = False  # the class template lists the members
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_attributes_as_param_list = False

# No network in the build: intersphinx has no inventories (links stay plain text).
intersphinx_mapping: dict = {}

# -- gallery --------------------------------------------------------------------------------------
sphinx_gallery_conf = {
    "examples_dirs": ["../examples"],
    "gallery_dirs": ["auto_examples"],
    "filename_pattern": r".*\.py$",          # run every example, not only plot_*.py
    "ignore_pattern": r"__init__\.py|/_",
    "within_subsection_order": "quadrs_docs.GalleryOrder",
    "reset_argv": "quadrs_docs.gallery_argv",  # each example writes its figure into the build tree
    "download_all_examples": False,
    "remove_config_comments": True,
    "show_memory": False,
    "min_reported_time": 1e9,
    "abort_on_example_error": True,
    "matplotlib_animations": False,
    "capture_repr": (),
}

# -- HTML -----------------------------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"quadrs {release}"
html_static_path = ["_static"]
html_css_files = ["quadrs.css"]
html_show_sourcelink = False
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
    "navbar_align": "left",
    "header_links_before_dropdown": 7,
}
# The guide's pages are one column (no section navigation, which they do not have); the gallery
# and the API reference keep theirs.
html_sidebars = {p.stem: [] for p in HERE.glob("*.md")}
