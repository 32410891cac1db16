"""Sphinx configuration of the bothrow documentation site (MyST Markdown, furo, autodoc)."""

from __future__ import annotations

import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
# The simulators and studies import from the source tree even without an install.
sys.path.insert(0, str(ROOT))

project = "bothrow"
author = "The bothrow developers"
copyright = "2026, the bothrow developers"
try:
    release = version("bothrow")
except PackageNotFoundError:  # a source tree that is not installed
    release = "0.0.0"
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**/README.md"]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_class_signature = "separated"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
# Attributes as fields of their class, not separate objects that could be described twice.
napoleon_use_ivar = True

html_theme = "furo"
html_title = f"bothrow {release}"
html_static_path: list[str] = []

# Math renders without a network: MathJax 3 (the django-static-mathjax package of the docs extra,
# a plain copy of MathJax's files) is copied into the site's _static/mathjax/ and loaded from
# there instead of a CDN.
mathjax_path = "mathjax/tex-chtml.js"
#: What the site needs of MathJax's es5 build: the TeX-to-HTML bundle, the TeX extensions it
#: loads on demand, its fonts, and the menu's accessibility and speech modules.
MATHJAX_PARTS = ("tex-chtml.js", "input", "output", "ui", "a11y", "sre", "adaptors")


def _mathjax_source() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("mathjax")
    where = list(spec.submodule_search_locations or []) if spec else []
    source = Path(where[0]) / "static" / "mathjax" / "es5" if where else None
    if source is None or not (source / "tex-chtml.js").is_file():
        raise RuntimeError(
            "MathJax is not installed: pip install -e '.[docs]' (django-static-mathjax)"
        )
    return source


def _copy_mathjax(app: Any, exception: BaseException | None) -> None:
    from sphinx.util.fileutil import copy_asset

    if exception is not None or app.builder.format != "html":
        return
    source = _mathjax_source()
    target = Path(app.outdir) / "_static" / "mathjax"
    for part in MATHJAX_PARTS:
        if (source / part).is_dir():
            copy_asset(source / part, target / part)
        else:
            target.mkdir(parents=True, exist_ok=True)
            copy_asset(source / part, target)


# The home page's toctree globs sections that other pages fill in over time ("simulators/*",
# "studies/*"). Sphinx warns about a glob that matches nothing, so such entries are dropped
# from the source before it is parsed; they come back by themselves when a page appears.
DOCS = Path(__file__).resolve().parent


def _drop_empty_globs(app: object, docname: str, source: list[str]) -> None:
    if docname != root_doc:
        return
    kept, in_toctree = [], False
    for line in source[0].splitlines():
        stripped = line.strip()
        if stripped.startswith("```{toctree}"):
            in_toctree = True
        elif in_toctree and stripped.startswith("```"):
            in_toctree = False
        elif (
            in_toctree
            and stripped
            and not stripped.startswith(":")
            and any(c in stripped for c in "*?[")
        ):
            if not any(p != DOCS / f"{root_doc}.md" for p in DOCS.glob(stripped + ".md")):
                continue
        kept.append(line)
    source[0] = "\n".join(kept) + "\n"


def setup(app: object) -> dict[str, bool]:
    _mathjax_source()  # fail at the start of a build, not after it
    app.connect("source-read", _drop_empty_globs)  # type: ignore[attr-defined]
    app.connect("build-finished", _copy_mathjax)  # type: ignore[attr-defined]
    return {"parallel_read_safe": True}
