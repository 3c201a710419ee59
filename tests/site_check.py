"""Check a built documentation site (``make docs``, ``site/``): links, images, requests, errors.

Two passes over every HTML page of the folder:

* **links** (from the files, :func:`link_problems`): every ``href`` and ``src`` of ``a``,
  ``link``, ``img``, ``script``, ``source``, ``iframe``, ``video`` and ``audio`` that is not a
  ``data:``, ``mailto:`` or ``javascript:`` URL must name a file inside the site folder that
  exists (a folder counts when it holds ``index.html``), and its ``#fragment``, when it has one,
  an ``id`` (or ``name``) of that page; a ``file:`` URL, or one with a host
  (``https://...``, ``//...``), is a problem: the site is read offline and whole;
* **the browser** (``page_check.Chromium``, Debian's ``chromium`` driven by Playwright with the
  network blocked): every page loads with every image loaded, no request outside the site folder
  (which also fails it), no script error or error-level console message, and a first viewport
  that is not blank. The report's text-layout check is not applied: the theme's off-canvas
  navigation drawer and its header (the site's name and the page's title, swapped on scroll)
  share boxes with the page by design, hidden by transforms the check does not see.

``404.html`` is left out: a web server's page, whose links are absolute from the server's root.

From a shell: ``python tests/site_check.py site`` (exit status 1 on any problem).
"""

from __future__ import annotations

import sys
import urllib.parse
from html.parser import HTMLParser
from pathlib import Path

from page_check import Chromium

#: Pages not checked (see the module docstring).
SKIPPED_PAGES = frozenset({"404.html"})
#: ``(tag, attribute)`` pairs that reference another file.
REFERENCES = {
    "a": "href",
    "link": "href",
    "img": "src",
    "script": "src",
    "source": "src",
    "iframe": "src",
    "video": "src",
    "audio": "src",
}
#: Schemes that name no file to check.
IGNORED_SCHEMES = frozenset({"data", "mailto", "javascript", "blob", "about"})


class _Page(HTMLParser):
    """The ids of a page and the URLs it references, as ``(line, tag, url)``."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.ids: set[str] = set()
        self.refs: list[tuple[int, str, str]] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        for key in ("id", "name") if tag == "a" else ("id",):
            if attrs.get(key):
                self.ids.add(attrs[key])
        wanted = REFERENCES.get(tag)
        if wanted and attrs.get(wanted) is not None:
            self.refs.append((self.getpos()[0], tag, attrs[wanted]))
        if tag == "img" and attrs.get("srcset"):
            for part in attrs["srcset"].split(","):
                if part.strip():
                    self.refs.append((self.getpos()[0], tag, part.split()[0]))

    handle_startendtag = handle_starttag


def parse_page(path: Path) -> _Page:
    """The page's ids and references."""
    page = _Page()
    page.feed(path.read_text(encoding="utf-8"))
    page.close()
    return page


def site_pages(site: Path) -> list[Path]:
    """Every HTML page of the site to check, sorted."""
    return sorted(p for p in site.rglob("*.html") if str(p.relative_to(site)) not in SKIPPED_PAGES)


def link_problems(site: str | Path, pages: list[Path] | None = None) -> list[str]:
    """Every broken or outward reference of the pages, as ``page:line: <tag> url: why``."""
    site = Path(site).resolve()
    pages = site_pages(site) if pages is None else pages
    parsed: dict[Path, _Page] = {}

    def ids_of(path: Path) -> set[str]:
        if path not in parsed:
            parsed[path] = parse_page(path)
        return parsed[path].ids

    out = []
    for page in pages:
        page = page.resolve()
        for line, tag, url in (parsed.get(page) or parsed.setdefault(page, parse_page(page))).refs:
            where = f"{page.relative_to(site)}:{line}: <{tag}> {url!r}"
            parts = urllib.parse.urlsplit(url)
            scheme = parts.scheme.lower()
            if scheme in IGNORED_SCHEMES:
                continue
            if scheme or parts.netloc:
                out.append(f"{where}: leaves the site ({scheme or 'network'} URL)")
                continue
            path = urllib.parse.unquote(parts.path)
            if path.startswith("/"):
                out.append(f"{where}: absolute path (the site is opened from disk)")
                continue
            target = (page.parent / path).resolve() if path else page
            if not target.is_relative_to(site):
                out.append(f"{where}: outside the site folder")
                continue
            if target.is_dir():
                target = target / "index.html"
            if not target.is_file():
                out.append(f"{where}: no such file {target.relative_to(site)}")
                continue
            fragment = urllib.parse.unquote(parts.fragment)
            if fragment and target.suffix == ".html" and fragment not in ids_of(target):
                out.append(f"{where}: no anchor #{fragment} in {target.relative_to(site)}")
    return out


def browser_problems(site: str | Path, pages: list[Path] | None = None) -> list[str]:
    """What Chromium sees wrong on each page (see the module docstring), ``page: problem``."""
    site = Path(site).resolve()
    pages = site_pages(site) if pages is None else pages
    out = []
    with Chromium() as browser:
        for page in pages:
            check = browser.check(page, report_dir=site, full_page=False, layout=False)
            out += [f"{page.relative_to(site)}: {problem}" for problem in check.problems()]
    return out


def check_site(site: str | Path) -> list[str]:
    """Every problem of the site: :func:`link_problems` then :func:`browser_problems`."""
    site = Path(site).resolve()
    pages = site_pages(site)
    if not pages:
        return [f"no HTML page in {site}"]
    return link_problems(site, pages) + browser_problems(site, pages)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python tests/site_check.py SITE_FOLDER", file=sys.stderr)
        return 2
    problems = check_site(args[0])
    for problem in problems:
        print(problem)
    print(f"{len(site_pages(Path(args[0])))} pages, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
