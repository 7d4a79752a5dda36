"""Sphinx helpers of the quadrs documentation.

* **MathJax offline.** The build serves MathJax 3 itself: ``tex-svg-full.js`` (every TeX extension
  and the SVG fonts in one file) is copied from the ``django-static-mathjax`` wheel (a PyPI package
  that only ships MathJax's files; the ``docs`` extra installs it) into ``_static/mathjax/``, so
  the pages need no CDN. Without it the build stops with a warning naming the package.
* **README sections in pages that GitHub also shows.** ``docs/effects.md`` and
  ``docs/estimation.md`` are read on GitHub as they are; on the site, a line that is just
  ``<!-- readme: NAME -->`` (or ``<!-- readme: NAME | Heading -->``, under a heading of its own)
  in them is replaced by the README's section between
  ``<!-- docs:NAME -->`` and ``<!-- /docs:NAME -->`` (the other pages use MyST's ``{include}``
  with the same markers).
* **Gallery figures.** Each example writes its figure to the path given as its first argument;
  in the gallery that path is in the build tree (``_build/gallery-figures/``), so that building the
  docs never touches ``docs/img/``.
"""

from __future__ import annotations

import importlib.util
import re
import shutil
from pathlib import Path
from typing import Any, Dict, List, Optional

from sphinx.util import logging

logger = logging.getLogger(__name__)

DOCS = Path(__file__).resolve().parents[1]
README = DOCS.parent / "README.md"
MATHJAX_FILE = "tex-svg-full.js"


def _mathjax_dir() -> Optional[Path]:
    spec = importlib.util.find_spec("mathjax")  # the django-static-mathjax wheel; not imported
    if spec is None or not spec.submodule_search_locations:
        return None
    for base in spec.submodule_search_locations:
        es5 = Path(base) / "static" / "mathjax" / "es5"
        if (es5 / MATHJAX_FILE).is_file():
            return es5
    return None


def readme_section(name: str) -> str:
    """The README's text between ``<!-- docs:NAME -->`` and ``<!-- /docs:NAME -->``."""
    text = README.read_text(encoding="utf-8")
    m = re.search(rf"<!-- docs:{re.escape(name)} -->\n(.*?)<!-- /docs:{re.escape(name)} -->", text, re.S)
    if m is None:
        raise ValueError(f"README.md has no section marked docs:{name}")
    # README links are relative to the repository root; pages are in docs/.
    text = m.group(1).replace("](docs/", "](")
    # The README's own anchors, in the page that holds each section on the site.
    return text.replace("](#vehicle-effects)", "](models.md#vehicle-effects)")


def _readme_block(m: "re.Match[str]") -> str:
    heading = m.group(2)
    return (f"## {heading.strip()}\n\n" if heading else "") + readme_section(m.group(1))


def _source_read(app: Any, docname: str, source: List[str]) -> None:
    source[0] = re.sub(r"^<!-- readme: ([\w-]+)(?: \| ([^>]*?))? -->$", _readme_block, source[0], flags=re.M)


def _config_inited(app: Any, config: Any) -> None:
    es5 = _mathjax_dir()
    app._quadrs_mathjax = es5
    if es5 is None:
        logger.warning("MathJax not found: pip install django-static-mathjax (in the docs extra: "
                       "pip install '.[docs]'); equations would need a CDN")
        return
    config.mathjax_path = f"mathjax/{MATHJAX_FILE}"


def _build_finished(app: Any, exc: Optional[BaseException]) -> None:
    es5 = getattr(app, "_quadrs_mathjax", None)
    if exc is not None or es5 is None or app.builder.format != "html":
        return
    target = Path(app.outdir) / "_static" / "mathjax"
    target.mkdir(parents=True, exist_ok=True)
    shutil.copy2(es5 / MATHJAX_FILE, target / MATHJAX_FILE)


ORDER = ("models_step", "discretization", "linear_validity", "lqr_step", "montecarlo_dispersion",
         "montecarlo_dask", "gust_rejection", "lqg_estimation", "figure8_tracking", "gym_hover")


class GalleryOrder:
    """sphinx-gallery's ``within_subsection_order``: the order of :data:`ORDER`, then by name."""

    def __init__(self, src_dir: str) -> None:
        self.src_dir = src_dir

    def __call__(self, filename: str) -> Any:
        stem = Path(filename).stem
        return (ORDER.index(stem), "") if stem in ORDER else (len(ORDER), stem)

    def __repr__(self) -> str:
        return f"<{type(self).__name__}>"


def gallery_argv(gallery_conf: Dict[str, Any], script_vars: Dict[str, Any]) -> List[str]:
    """sphinx-gallery's ``reset_argv``: the figure path each example is given."""
    out = DOCS / "_build" / "gallery-figures"
    out.mkdir(parents=True, exist_ok=True)
    return [str(out / (Path(script_vars["src_file"]).stem + ".png"))]


def setup(app: Any) -> Dict[str, Any]:
    app.connect("config-inited", _config_inited)
    app.connect("source-read", _source_read)
    app.connect("build-finished", _build_finished)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
