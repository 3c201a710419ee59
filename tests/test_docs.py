"""The documentation site (``mkdocs.yml``, ``make docs``): built with warnings as errors and
checked in headless Chromium (``tests/site_check.py``).

The site is built as ``make docs`` builds it but for the notebooks, which are rendered from the
stored ``.ipynb`` files (no outputs) instead of being executed again: ``tests/test_notebooks.py``
executes them. Negative controls: a copy of the built site with, on one page, a broken link, a
missing anchor, a missing image, an image from the network and a console error, each of which
the check must name; and a tiny MkDocs project whose strict build must fail on a link to a
missing page and on a cross-reference to a missing API object.
"""

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
import site_check

pytestmark = pytest.mark.docs

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
#: Pages the site must have (nav entries), as built files.
PAGES = (
    "index.html",
    "notation.html",
    "model.html",
    "predictive-levels.html",
    "inputs.html",
    "guides/own-data.html",
    "guides/hand-labels.html",
    "guides/reading-a-report.html",
    "guides/running-a-study.html",
    "notebooks/index.html",
    "notebooks/01_walk_switching.html",
    "notebooks/02_hyperparameter_posterior.html",
    "notebooks/03_latent_trajectory_posterior.html",
    "notebooks/04_your_own_data.html",
    "api/index.html",
)


def _mkdocs(config: Path, site: Path, **env) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)],
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1", **env},
        capture_output=True,
        text=True,
        timeout=600,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("docs")
    proc = _mkdocs(
        ROOT / "mkdocs.yml",
        tmp / "site",
        BAYES_GPDM_DOCS_NOTEBOOKS=str(ROOT / "notebooks"),
        BAYES_GPDM_DOCS_CACHE=str(tmp / "cache"),
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return tmp / "site"


def test_the_site_has_every_page(site):
    missing = [page for page in PAGES if not (site / page).is_file()]
    assert not missing
    api = {p.stem for p in (DOCS / "api").glob("*.md")}
    assert {p.stem for p in (site / "api").glob("*.html")} == api


def test_every_module_is_in_the_api_reference():
    listed = set()
    for page in (DOCS / "api").glob("*.md"):
        for line in page.read_text().splitlines():
            if line.startswith("::: "):
                listed.add(line[4:].strip())
    modules = set()
    for path in (ROOT / "bayes_gpdm").rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if parts[-1] not in ("__main__", "version"):
            modules.add(".".join(parts))
    assert sorted(modules - listed) == []
    assert sorted(listed - modules) == []


def test_no_broken_link_image_request_or_console_error(site):
    problems = site_check.check_site(site)
    assert not problems, "\n".join(problems)


def test_mathematics_is_mathml_and_nothing_loads_mathjax(site):
    for page in ("model.html", "notebooks/01_walk_switching.html", "api/switching.html"):
        text = (site / page).read_text()
        assert "<math " in text, page
        assert "arithmatex" not in text and "mathjax" not in text.lower(), page


def test_the_check_names_each_planted_fault(site, tmp_path):
    tiny = tmp_path / "site"
    shutil.copytree(site, tiny)  # a copy, checked on two of its pages
    pages = [tiny / "index.html", tiny / "notation.html"]
    planted = (
        '<a href="missing.html">a missing page</a>'
        '<a href="notation.html#no-such-anchor">a missing anchor</a>'
        '<img src="missing.png" alt="a missing image">'
        '<img src="https://example.com/remote.png" alt="an image from the network">'
        '<script>console.error("planted console error")</script>'
    )
    index = tiny / "index.html"
    index.write_text(index.read_text().replace("</article>", planted + "</article>", 1))
    assert planted in index.read_text()
    links = site_check.link_problems(tiny, pages)
    assert len(links) == 4, links
    assert any("'missing.html'" in p and "no such file" in p for p in links)
    assert any("<img> 'missing.png'" in p and "no such file" in p for p in links)
    assert any("no anchor #no-such-anchor in notation.html" in p for p in links)
    assert any("https://example.com/remote.png" in p and "leaves the site" in p for p in links)
    browser = site_check.browser_problems(tiny, pages)
    assert all(p.startswith("index.html: ") for p in browser), browser
    assert any("broken image" in p and "missing.png" in p for p in browser)
    assert any("network request: https://example.com/remote.png" in p for p in browser)
    assert any("planted console error" in p for p in browser)


def test_the_strict_build_fails_on_a_broken_cross_reference(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "index.md").write_text(
        "# Tiny\n\n[a page that is not there](nowhere.md)\n\n"
        "[an API object that is not there][bayes_gpdm.motion.bvh.no_such_function]\n\n"
        "::: bayes_gpdm.motion.tpose\n"
    )
    config = tmp_path / "mkdocs.yml"
    config.write_text(
        "site_name: tiny\n"
        f"docs_dir: {tmp_path / 'docs'}\n"
        "theme:\n  name: material\n  font: false\n"
        f"plugins:\n  - mkdocstrings:\n      handlers:\n        python:\n"
        f"          paths: [{ROOT}]\n"
    )
    proc = _mkdocs(config, tmp_path / "site")
    assert proc.returncode != 0
    assert "nowhere.md" in proc.stderr
    assert "bayes_gpdm.motion.bvh.no_such_function" in proc.stderr


def test_notebook_pages_say_how_they_were_rendered(site):
    for page in sorted((site / "notebooks").glob("0*.html")):
        assert "Shown without outputs" in page.read_text(), page.name


def test_an_executed_notebook_is_current_until_its_source_or_preset_changes(tmp_path):
    spec = importlib.util.spec_from_file_location(
        "execute_notebooks", ROOT / "scripts" / "execute_notebooks.py"
    )
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    source = tmp_path / "src" / "01_walk_switching.ipynb"
    source.parent.mkdir()
    shutil.copy(ROOT / "notebooks" / source.name, source)
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    nb = nbformat.read(source, as_version=4)
    nb.metadata[ex.META_KEY] = {"source_sha256": ex.source_digest(source), "preset": "ci"}
    nbformat.write(nb, out_dir / source.name)
    # current: returned as it is, nothing executed
    assert ex.execute_cached(source, out_dir, preset="ci") == (out_dir / source.name, None)
    assert not ex.is_current(out_dir / source.name, ex.source_digest(source), "full")
    source.write_text(source.read_text().replace("01 ·", "01 -", 1))
    assert not ex.is_current(out_dir / source.name, ex.source_digest(source), "ci")
    assert not ex.is_current(tmp_path / "nothing.ipynb", ex.source_digest(source), "ci")
