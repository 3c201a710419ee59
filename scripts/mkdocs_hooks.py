"""MkDocs hooks of the documentation site (``mkdocs.yml``: ``hooks``), all at build time, offline.

* **The notebooks**: the four notebooks are added to the site as ``notebooks/<name>.ipynb``
  (rendered by mkdocs-jupyter) from the folder named by ``$BAYES_GPDM_DOCS_NOTEBOOKS``, which
  must be named ``notebooks``: by default ``build/docs/notebooks``, where ``make docs`` puts them
  executed by ``scripts/execute_notebooks.py``; ``notebooks`` renders the stored ones, without
  outputs, as the test of the site does. A missing notebook fails the build.
* **Mathematics as MathML**: ``$...$`` / ``$$...$$`` in the Markdown pages (kept intact by
  ``pymdownx.arithmatex`` in its generic mode) and in the notebooks' Markdown cells are
  converted to MathML by ``latex2mathml``, which Chromium renders natively: no MathJax, no
  script, nothing fetched. nbconvert's MathJax ``<script>`` tags are removed from the notebooks.
* **The preset**: a notebook page starts with a note of the preset it was executed under (from
  the metadata ``scripts/execute_notebooks.py`` writes), or that it is shown without outputs.
* **Links a notebook's run printed** to a file of its own temporary folder (``file://``; the
  folder is gone after the run) become the path as code, so that no link leaves the site.
"""

from __future__ import annotations

import html
import json
import os
import re
from pathlib import Path

from latex2mathml.converter import convert as latex_to_mathml
from mkdocs.exceptions import PluginError
from mkdocs.plugins import event_priority
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOK_NAMES = (
    "01_walk_switching",
    "02_hyperparameter_posterior",
    "03_latent_trajectory_posterior",
    "04_your_own_data",
)
NOTEBOOKS_ENV = "BAYES_GPDM_DOCS_NOTEBOOKS"
DEFAULT_NOTEBOOKS = "build/docs/notebooks"
#: Metadata key of an executed notebook (``scripts/execute_notebooks.py``, ``META_KEY``).
EXECUTED_KEY = "bayes_gpdm_docs"

_ARITHMATEX = re.compile(
    r'<(?P<tag>span|div) class="arithmatex">(?P<body>.*?)</(?P=tag)>', re.DOTALL
)
_MATHJAX = re.compile(r"<!-- Load mathjax -->.*?<!-- End of mathjax configuration -->", re.DOTALL)
_MARKDOWN_CELL = re.compile(r'<div class="[^"]*\bjp-MarkdownOutput\b[^"]*"[^>]*>')
_DIV = re.compile(r"<(/?)div\b")
_CODE = re.compile(r"(<pre\b.*?</pre>|<code\b.*?</code>)", re.DOTALL)
_DOLLARS = re.compile(r"\$\$(.+?)\$\$|\$(?!\s)([^$\n]+?)(?<!\s)\$", re.DOTALL)
_FILE_LINK = re.compile(r'<a href="file://[^"]*"[^>]*>(.*?)</a>', re.DOTALL)


def notebooks_folder() -> Path:
    """The folder the notebooks are rendered from (``$BAYES_GPDM_DOCS_NOTEBOOKS``)."""
    folder = Path(os.environ.get(NOTEBOOKS_ENV) or DEFAULT_NOTEBOOKS)
    return folder if folder.is_absolute() else ROOT / folder


def mathml(tex: str, *, block: bool) -> str:
    """LaTeX (HTML-escaped, as it stands in the page) as a MathML element."""
    return latex_to_mathml(html.unescape(tex).strip(), display="block" if block else "inline")


@event_priority(100)  # before mkdocs-jupyter's on_files, which takes every .ipynb it is given
def on_files(files, config):
    folder = notebooks_folder()
    if folder.name != "notebooks":
        raise PluginError(f"${NOTEBOOKS_ENV}={folder}: the folder must be named notebooks")
    for name in NOTEBOOK_NAMES:
        path = folder / f"{name}.ipynb"
        if not path.is_file():
            raise PluginError(
                f"no notebook {path}: run `python scripts/execute_notebooks.py --out {folder}` "
                f"(make docs does), or set ${NOTEBOOKS_ENV}=notebooks to render the stored "
                "notebooks without outputs"
            )
        # a File whose src_dir / src_uri is the notebook (mkdocs-jupyter's wrapper of a File
        # reads the path from src_dir, so File.generated's abs_src_path would be lost)
        files.append(
            File(
                f"notebooks/{name}.ipynb",
                src_dir=str(folder.parent),
                dest_dir=config.site_dir,
                use_directory_urls=config.use_directory_urls,
            )
        )
    return files


def _arithmatex(match: re.Match) -> str:
    body = match["body"].strip()
    block = match["tag"] == "div"
    for left, right in ((r"\(", r"\)"), (r"\[", r"\]"), ("$$", "$$"), ("$", "$")):
        if body.startswith(left) and body.endswith(right):
            body = body[len(left) : len(body) - len(right)]
            break
    return mathml(body, block=block)


def _dollars(text: str) -> str:
    """``$$...$$`` and ``$...$`` outside ``<pre>`` and ``<code>`` as MathML."""
    parts = _CODE.split(text)
    for i in range(0, len(parts), 2):  # the even parts are outside code
        parts[i] = _DOLLARS.sub(
            lambda m: mathml(m[1], block=True) if m[1] is not None else mathml(m[2], block=False),
            parts[i],
        )
    return "".join(parts)


def notebook_math(page_html: str) -> str:
    """Every notebook Markdown cell's ``$`` mathematics as MathML; MathJax's scripts removed."""
    page_html = _MATHJAX.sub("", page_html)
    out, pos = [], 0
    for start in _MARKDOWN_CELL.finditer(page_html):
        if start.start() < pos:
            continue
        depth, end = 1, None
        for tag in _DIV.finditer(page_html, start.end()):
            depth += -1 if tag[1] else 1
            if depth == 0:
                end = tag.start()
                break
        if end is None:
            break
        out += [page_html[pos : start.end()], _dollars(page_html[start.end() : end])]
        pos = end
    out.append(page_html[pos:])
    return "".join(out)


def preset_note(path: str | Path) -> str:
    """An admonition saying under which preset the notebook at ``path`` was executed."""
    meta = json.loads(Path(path).read_text(encoding="utf-8")).get("metadata", {})
    run = meta.get(EXECUTED_KEY)
    if run is None:
        title, text = (
            "Shown without outputs",
            "This build rendered the stored notebook, which holds no outputs; "
            "<code>make docs</code> executes it.",
        )
    else:
        preset = html.escape(str(run.get("preset")))
        title = f"Executed by <code>make docs</code> under the preset <code>{preset}</code>"
        text = (
            "The <code>ci</code> preset's tiny settings only check that the notebook runs: "
            "its numbers and diagnostics are not meant to be read. "
            "<code>make docs DOCS_NOTEBOOK_PRESET=full</code> runs the researcher's settings."
            if run.get("preset") == "ci"
            else "The first output below lists the settings of this preset."
        )
    return (
        f'<div class="admonition note"><p class="admonition-title">{title}</p>'
        f"<p>{text}</p></div>"
    )


def on_page_content(html_text, page, config, files):
    html_text = _ARITHMATEX.sub(_arithmatex, html_text)
    if page.file.src_uri.endswith(".ipynb"):
        html_text = notebook_math(html_text)
        html_text = _FILE_LINK.sub(r"<code>\1</code>", html_text)
        html_text = preset_note(page.file.abs_src_path) + html_text
    return html_text
