"""Check a generated HTML report in headless Chromium: content, loaded images, no network.

A report is *self-contained* when it opens from disk, offline, and looks right. This module opens
the page in a real browser (Debian's ``chromium``, driven by Playwright) and checks, from the DOM
and from a full-page screenshot, that

* the page has content (body text, or images / SVG / video),
* every ``<img>`` loaded (``complete`` and a non-zero natural size),
* nothing requests the network: every requested URL has scheme ``file:``, ``data:``, ``blob:`` or
  ``about:``; and no ``file:`` URL points outside the report's folder,
* no script error or error-level console message was logged,
* no two text boxes overlap and none is cut at the page's width: every line box of every
  visible text node (``Range.getClientRects``) against every other, and against the
  viewport's width (:func:`text_layout_problems`); the same check runs on the text a
  matplotlib figure draws (:func:`figure_text_boxes`), since a figure's text is pixels on the
  page,
* the screenshot is not blank (the fraction of pixels that differ from the modal, background
  colour is at least a threshold).

Every request the page makes goes through Playwright's request routing (``BrowserContext.route``
and ``route_web_socket``): it is *recorded*, and anything but a ``file:`` URL inside the report
folder is *failed* (``ERR_BLOCKED_BY_CLIENT``; a host-resolver rule that resolves no name is a
second guard), so the check is hermetic and quick: a page that needs the internet, or a file
elsewhere on this machine, shows up as a listed request and a broken image, never as a slow or
flaky download or a page that works only here.

Playwright starts the browser given by :func:`find_chromium` (``executable_path``; it downloads no
browser of its own), in a fresh context per page, with a deadline on every wait; it removes the
browser's temporary profile and ends its process group on close.

Usage from a test::

    check = check_page(out / "index.html", screenshot_path=tmp_path / "page.png")
    assert not check.problems(), check.problems()

or from a shell: ``python tests/page_check.py reports/walk/index.html --screenshot a.png``
(exit status 1 when there are problems). This is test tooling, not part of the installed package:
tests import it as ``page_check`` (``tests/conftest.py`` puts ``tests/`` on ``sys.path``).
"""

from __future__ import annotations

import argparse
import atexit
import dataclasses
import io
import json
import os
import re
import shutil
import struct
import sys
import time
import urllib.parse
import urllib.request
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from playwright.sync_api import Error as PlaywrightError
from playwright.sync_api import TimeoutError as PlaywrightTimeout
from playwright.sync_api import sync_playwright

from bayes_gpdm.errors import BayesGPDMError

#: URL schemes that do not leave the machine.
LOCAL_SCHEMES = frozenset({"file", "data", "blob", "about"})
#: Names tried on ``PATH`` when ``$BAYES_GPDM_CHROMIUM`` is not set.
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
#: Environment variable naming the browser executable.
CHROMIUM_ENV = "BAYES_GPDM_CHROMIUM"
#: Tallest screenshot taken, in CSS pixels (Chromium's own limit is near 2**15).
MAX_SCREENSHOT_HEIGHT = 16384
#: Characters of a ``data:`` image source kept in :attr:`PageCheck.images`.
SRC_PREFIX = 60
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class BrowserError(BayesGPDMError, RuntimeError):
    """Chromium is missing, failed to start, timed out, or answered a command with an error."""


# --------------------------------------------------------------------------------------------
# The result
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PageCheck:
    """What headless Chromium saw on one page.

    Attributes:
        url: the ``file://`` URL that was opened.
        images: one dict per ``<img>`` in document order: ``src`` (``data:`` URIs cut to
            :data:`SRC_PREFIX` characters, other URLs in full), ``complete``, ``natural_width``,
            ``natural_height``.
        broken_images: the ``src`` of every image that is not ``complete`` or has a zero natural
            size.
        requests: every URL the page requested, in order, once: those that went through the
            request routing (every scheme but ``data:``) and WebSocket URLs.
        network_requests: those whose scheme is not in :data:`LOCAL_SCHEMES`.
        outside_requests: local paths of ``file:`` requests outside the report folder.
        text_length: characters of ``document.body.innerText``, whitespace stripped at both ends.
        num_headings, num_tables, num_figures, num_svg, num_video: element counts
            (``h1``-``h6``, ``table``, ``figure``, ``svg``, ``video``).
        page_width, page_height: the document's scroll size in CSS pixels.
        console_errors: uncaught script errors (``pageerror``), and ``console.error`` /
            ``console.assert`` messages and error-level browser log entries (e.g. a failed
            resource load), which Playwright reports as ``console`` events, as text.
        screenshot_path: where the full-page PNG was saved (``None`` if not asked for).
        screenshot_size: ``(width, height)`` of the screenshot, read from its PNG header.
        nonblank_fraction: fraction of screenshot pixels whose colour differs from the modal
            (background) colour.
        text_layout: :func:`text_layout_problems` of the page's text line boxes at its
            viewport width (overlapping boxes, boxes cut at the width).
    """

    url: str
    images: tuple[dict, ...]
    broken_images: tuple[str, ...]
    requests: tuple[str, ...]
    network_requests: tuple[str, ...]
    outside_requests: tuple[str, ...]
    text_length: int
    num_headings: int
    num_tables: int
    num_figures: int
    num_svg: int
    num_video: int
    page_width: int
    page_height: int
    console_errors: tuple[str, ...]
    screenshot_path: Path | None
    screenshot_size: tuple[int, int]
    nonblank_fraction: float
    text_layout: tuple[str, ...] = ()

    def problems(
        self, *, min_text_length: int = 1, min_nonblank_fraction: float = 1e-4
    ) -> list[str]:
        """Every failed expectation, one readable line each; empty for a good page.

        Args:
            min_text_length: a page with less body text than this and no image, SVG or video has
                no content.
            min_nonblank_fraction: a screenshot with a smaller fraction of non-background pixels
                is blank.
        """
        out = []
        media = len(self.images) + self.num_svg + self.num_video
        if self.text_length < min_text_length and media == 0:
            out.append(
                f"no content: body text is {self.text_length} characters (expected at least "
                f"{min_text_length}) and there is no image, svg or video"
            )
        out += [f"broken image: {src}" for src in self.broken_images]
        out += [f"network request: {url}" for url in self.network_requests]
        out += [f"file outside the report folder: {path}" for path in self.outside_requests]
        out += [f"console error: {text}" for text in self.console_errors]
        out += [f"text layout: {text}" for text in self.text_layout]
        if self.nonblank_fraction < min_nonblank_fraction:
            out.append(
                f"blank screenshot: {self.nonblank_fraction:.2e} of the pixels differ from the "
                f"background (expected at least {min_nonblank_fraction:.0e})"
            )
        return out

    def to_dict(self) -> dict:
        """A JSON-ready dict of every field (paths as strings)."""
        d = dataclasses.asdict(self)
        d["screenshot_path"] = None if self.screenshot_path is None else str(self.screenshot_path)
        return d


# --------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------


def classify_requests(
    urls: Iterable[str], report_dir: str | Path
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Split requested URLs into network requests and local files outside ``report_dir``.

    A URL is a network request when its scheme is not in :data:`LOCAL_SCHEMES`; a ``file:`` URL
    is *outside* when its resolved path is not ``report_dir`` or below it (symbolic links
    resolved on both sides).

    Returns:
        ``(network_requests, outside_paths)``, each in first-seen order without repeats.
    """
    root = Path(report_dir).resolve()
    network, outside = [], []
    for url in dict.fromkeys(urls):
        parts = urllib.parse.urlsplit(url)
        scheme = parts.scheme.lower()
        if scheme not in LOCAL_SCHEMES:
            network.append(url)
        elif scheme == "file":
            path = Path(urllib.request.url2pathname(parts.path)).resolve()
            if not path.is_relative_to(root):
                outside.append(str(path))
    return tuple(network), tuple(dict.fromkeys(outside))


def png_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` from a PNG's IHDR chunk (bytes 16-24, big-endian)."""
    if len(data) < 24 or data[:8] != _PNG_SIGNATURE or data[12:16] != b"IHDR":
        raise BrowserError(
            f"the screenshot is not a PNG (first bytes {data[:16]!r}; expected the PNG "
            "signature followed by an IHDR chunk)"
        )
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def nonblank_fraction(rgb: np.ndarray) -> float:
    r"""Fraction of pixels whose colour differs from the modal colour (the background).

    .. math:: \frac{1}{N}\sum_{i=1}^{N} [c_i \ne \operatorname{mode}(c)]

    Args:
        rgb: ``(height, width, channels)`` integer image.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.size == 0:
        raise BrowserError(f"expected a non-empty (height, width, channels) image, got {rgb.shape}")
    flat = rgb.reshape(-1, rgb.shape[-1]).astype(np.uint64)
    packed = np.zeros(flat.shape[0], dtype=np.uint64)
    for c in range(flat.shape[1]):
        packed = (packed << np.uint64(8)) | flat[:, c]
    values, counts = np.unique(packed, return_counts=True)
    background = values[np.argmax(counts)]
    return float(np.mean(packed != background))


#: Pixels two text boxes may share, or a box may pass the width, before it counts (anti-aliasing
#: and sub-pixel line boxes).
TEXT_TOLERANCE_PX = 1.0


def text_layout_problems(
    boxes: Sequence[tuple[str, Sequence[float]]],
    width: float,
    height: float | None = None,
    *,
    node_ids: Sequence[int] | None = None,
    tol: float = TEXT_TOLERANCE_PX,
) -> tuple[str, ...]:
    """Overlapping and cut text boxes, one readable line each; empty for a clean layout.

    Args:
        boxes: ``(text, (x0, y0, x1, y1))`` per box, in pixels, y downwards.
        width: the page's (or figure's) width: a box with ``x0 < -tol`` or ``x1 > width + tol``
            is cut.
        height: the figure's height, likewise (``None`` for a page, which scrolls).
        node_ids: one id per box; boxes with the same id (the line boxes of one text node)
            are not compared with each other. Default: every box its own.
        tol: pixels of overlap or overhang that do not count.

    Two boxes overlap when their intersection is more than ``tol`` wide and more than ``tol``
    high.
    """
    ids = range(len(boxes)) if node_ids is None else node_ids
    items = [(i, t, tuple(float(v) for v in b)) for i, (t, b) in zip(ids, boxes, strict=True)]
    out = []
    for _, t, (x0, y0, x1, y1) in items:
        if x0 < -tol or x1 > width + tol:
            out.append(f"{t[:40]!r} is cut at the width {width:g} px (x {x0:.0f} to {x1:.0f})")
        elif height is not None and (y0 < -tol or y1 > height + tol):
            out.append(f"{t[:40]!r} is cut at the height {height:g} px (y {y0:.0f} to {y1:.0f})")
    items.sort(key=lambda it: it[2][1])
    for k, (i, t, (x0, y0, x1, y1)) in enumerate(items):
        for j, u, (a0, b0, a1, b1) in items[k + 1 :]:
            if b0 >= y1 - tol:  # sorted by top: no later box reaches down into this one
                break
            if i == j:
                continue
            w = min(x1, a1) - max(x0, a0)
            h = min(y1, b1) - max(y0, b0)
            if w > tol and h > tol:
                out.append(f"{t[:40]!r} overlaps {u[:40]!r} ({w:.0f} x {h:.0f} px)")
    return tuple(out)


def figure_text_boxes(fig) -> tuple[list[tuple[str, tuple[float, ...]]], float, float]:
    """Every text a matplotlib figure draws, as ``(text, (x0, y0, x1, y1))`` pixel boxes with
    y downwards (as on the page), and the figure's ``(width, height)`` in pixels.

    The figure is drawn once with the Agg renderer; a text counts when the renderer is asked
    to draw it (so hidden axes, empty strings and tick labels outside the view do not).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    renderer = canvas.get_renderer()
    drawn = {}
    draw_text = renderer.draw_text

    def recording(gc, x, y, s, prop, angle, ismath=False, mtext=None):
        if mtext is not None and str(s).strip():
            drawn[id(mtext)] = mtext
        return draw_text(gc, x, y, s, prop, angle, ismath=ismath, mtext=mtext)

    renderer.draw_text = recording  # instruments the real renderer; nothing is replaced
    fig.draw(renderer)
    width, height = float(fig.bbox.width), float(fig.bbox.height)
    boxes = []
    for t in drawn.values():
        b = t.get_window_extent(renderer)
        boxes.append((t.get_text(), (b.x0, height - b.y1, b.x1, height - b.y0)))
    return boxes, width, height


def _decode_png(data: bytes) -> np.ndarray:
    from PIL import Image  # pillow is a dependency of matplotlib

    with Image.open(io.BytesIO(data)) as img:
        return np.asarray(img.convert("RGB"))


def find_chromium() -> str:
    """Absolute path of the headless browser to use.

    ``$BAYES_GPDM_CHROMIUM`` if set (a path or a name on ``PATH``), else the first of
    :data:`CHROMIUM_NAMES` found on ``PATH``.

    Raises:
        BrowserError: nothing usable found; the message says how to install it.
    """
    wanted = os.environ.get(CHROMIUM_ENV)
    if wanted:
        found = shutil.which(wanted)
        if found is None:
            raise BrowserError(
                f"${CHROMIUM_ENV}={wanted!r} is not an executable file or a command on PATH"
            )
        return os.path.abspath(found)
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return os.path.abspath(found)
    raise BrowserError(
        f"no headless browser found: none of {', '.join(CHROMIUM_NAMES)} is on PATH and "
        f"${CHROMIUM_ENV} is not set. Install Debian's package (`apt-get install -y "
        f"--no-install-recommends chromium`, as .ci/run does) or point ${CHROMIUM_ENV} at a "
        "Chromium/Chrome executable"
    )


#: Chromium switches besides Playwright's own (which include ``--headless``, ``--no-sandbox``
#: for root in CI containers, ``--disable-dev-shm-usage``, ``--hide-scrollbars`` and
#: ``--force-color-profile=srgb``).
CHROMIUM_ARGS = ("--disable-gpu", "--host-resolver-rules=MAP * ~NOTFOUND")


# The function run in the page once it has loaded: waits (bounded) for every image to finish,
# lazy ones switched to eager so a long page is checked whole, then reads what PageCheck needs.
_PAGE_SCRIPT = """
async ([waitMs, srcPrefix, layout]) => {
  const images = Array.from(document.images);
  for (const im of images) { if (im.loading === 'lazy') im.loading = 'eager'; }
  const settled = im => im.complete ? Promise.resolve() : new Promise(resolve => {
    im.addEventListener('load', resolve, {once: true});
    im.addEventListener('error', resolve, {once: true});
  });
  await Promise.race([Promise.all(images.map(settled)),
                      new Promise(resolve => setTimeout(resolve, waitMs))]);
  const body = document.body, root = document.documentElement;
  const count = selector => document.querySelectorAll(selector).length;
  const textBoxes = [];
  const walker = document.createTreeWalker(body || root, NodeFilter.SHOW_TEXT);
  let index = 0;
  for (let node = walker.nextNode(); node && body && layout; node = walker.nextNode(), index++) {
    const text = node.textContent.trim();
    const parent = node.parentElement;
    if (!text || !parent || ['STYLE', 'SCRIPT', 'TITLE'].includes(parent.tagName)) continue;
    // not rendered: display none, visibility hidden, or inside a closed <details>
    if (!parent.checkVisibility({visibilityProperty: true})) continue;
    if (parent.closest('details:not([open]) > :not(summary)')) continue;
    const range = document.createRange();
    range.selectNodeContents(node);
    for (const r of range.getClientRects()) {
      if (r.width <= 0 || r.height <= 0) continue;
      textBoxes.push({index, text, box: [r.left + scrollX, r.top + scrollY,
                                         r.right + scrollX, r.bottom + scrollY]});
    }
  }
  return {
    images: images.map(im => {
      const src = im.currentSrc || im.src || im.getAttribute('src') || '';
      return {src: src.startsWith('data:') ? src.slice(0, srcPrefix) : src,
              complete: im.complete, natural_width: im.naturalWidth,
              natural_height: im.naturalHeight};
    }),
    textLength: body ? body.innerText.trim().length : 0,
    numHeadings: count('h1, h2, h3, h4, h5, h6'),
    numTables: count('table'),
    numFigures: count('figure'),
    numSvg: count('svg'),
    numVideo: count('video'),
    width: Math.max(root.scrollWidth, body ? body.scrollWidth : 0),
    height: Math.max(root.scrollHeight, body ? body.scrollHeight : 0),
    viewportWidth: root.clientWidth,
    textBoxes,
  };
}
"""

_DRIVER = None


def _driver():
    """The process's one Playwright driver (its sync API allows one at a time per thread)."""
    global _DRIVER
    if _DRIVER is None:
        _DRIVER = sync_playwright().start()
        atexit.register(_DRIVER.stop)
    return _DRIVER


class Chromium:
    """A headless Chromium; :meth:`check` opens pages in fresh, isolated browser contexts.

    Use as a context manager (``with Chromium() as browser: browser.check(path)``) to reuse one
    browser for several pages; :func:`check_page` launches one for a single page.

    Args:
        executable: browser to run (default :func:`find_chromium`).
        timeout_s: limit on the start-up.
        width, height: viewport size in CSS pixels (pages are laid out at this viewport).
    """

    def __init__(
        self,
        executable: str | None = None,
        *,
        timeout_s: float = 60.0,
        width: int = 1280,
        height: int = 800,
    ):
        self.executable = executable or find_chromium()
        self.height = height
        try:
            self._browser = _driver().chromium.launch(
                executable_path=self.executable,
                args=list(CHROMIUM_ARGS),
                chromium_sandbox=False,
                timeout=1000 * timeout_s,
            )
        except PlaywrightError as err:
            raise BrowserError(f"could not start {self.executable}: {err.message}") from None
        self.version = self._browser.version
        try:
            cdp = self._browser.new_browser_cdp_session()
            info = cdp.send("SystemInfo.getProcessInfo")["processInfo"]
            cdp.detach()
        except BaseException:
            self._browser.close()
            raise
        self._pid: int | None = next(int(p["id"]) for p in info if p["type"] == "browser")

    @property
    def pid(self) -> int | None:
        """Process id (and process-group id) of the browser; ``None`` once closed."""
        return self._pid

    @property
    def temp_dir(self) -> Path:
        """The browser's temporary profile (``--user-data-dir``, removed on close; Linux)."""
        args = Path(f"/proc/{self._pid}/cmdline").read_bytes().decode().split("\0")
        return Path(next(a for a in args if a.startswith("--user-data-dir=")).split("=", 1)[1])

    def close(self) -> None:
        """Close the browser (Playwright ends its process group and deletes the profile)."""
        if self._browser is not None:
            self._browser.close()
            self._browser, self._pid = None, None

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def check(
        self,
        html_path: str | Path,
        *,
        screenshot_path: str | Path | None = None,
        width: int = 1280,
        timeout_s: float = 60.0,
        report_dir: str | Path | None = None,
        settle_s: float = 0.25,
        full_page: bool = True,
        layout: bool = True,
    ) -> PageCheck:
        """Open ``html_path`` in a fresh browser context and check it (see :class:`PageCheck`).

        Args:
            html_path: the page, opened as a ``file://`` URL.
            screenshot_path: where to save the full-page PNG (not saved if ``None``; it is
                taken and measured in any case).
            width: viewport width in CSS pixels.
            timeout_s: limit on the whole check.
            report_dir: folder the page's local files must stay in (default: the page's).
            settle_s: requests and console messages are still collected this long after the
                load event.
            full_page: screenshot (and measure) the whole page; ``False``: the first viewport
                only, which is much quicker on a long page (the site check of the docs).
            layout: check the text layout (``False``: :attr:`PageCheck.text_layout` is empty,
                and the text's line boxes are not measured).

        Raises:
            BrowserError: the page does not exist, failed to load, or the browser timed out.
        """
        if self._browser is None:
            raise BrowserError("this Chromium was closed; start a new one")
        html_path = Path(html_path).resolve()
        if not html_path.is_file():
            raise BrowserError(f"no page to check at {html_path} (expected an HTML file)")
        report_dir = html_path.parent if report_dir is None else Path(report_dir)
        deadline = time.monotonic() + timeout_s
        url = html_path.as_uri()
        requests, errors = [], []

        def route(r):
            requests.append(r.request.url)
            if any(classify_requests([r.request.url], report_dir)):
                r.abort("blockedbyclient")
            else:
                r.continue_()

        def console(m):
            if m.type in ("error", "assert"):  # a failed resource load has no place in a line
                at, line, col = (m.location[k] for k in ("url", "lineNumber", "columnNumber"))
                at += f":{line + 1}" if line or col else ""
                errors.append(f"console.{m.type}: {m.text} ({at})")

        def ms_left():
            return max(1, round(1000 * (deadline - time.monotonic())))

        context = self._browser.new_context(
            viewport={"width": width, "height": self.height}, service_workers="block"
        )
        try:
            context.route("**/*", route)
            context.route_web_socket(
                re.compile(".*"), lambda ws: (requests.append(ws.url), ws.close())
            )
            page = context.new_page()
            page.on("console", console)
            page.on("pageerror", lambda e: errors.append(f"{e.name}: {e.message}"))
            page.goto(url, wait_until="load", timeout=ms_left())
            page.wait_for_timeout(min(1000 * settle_s, ms_left()))
            wait_ms = int(max(0.0, min(10_000.0, ms_left() - 1000.0)))
            dom = page.evaluate(_PAGE_SCRIPT, [wait_ms, SRC_PREFIX, layout])
            clip = {
                "x": 0,
                "y": 0,
                "width": max(width, int(dom["width"])),
                "height": max(1, min(int(dom["height"]), MAX_SCREENSHOT_HEIGHT)),
            }
            if not full_page:
                clip["height"] = min(clip["height"], self.height)
            png = page.screenshot(full_page=True, clip=clip, timeout=ms_left())
        except PlaywrightTimeout as err:
            raise BrowserError(f"{url} timed out after {timeout_s:g} s: {err.message}") from None
        except PlaywrightError as err:
            raise BrowserError(f"{url} did not load: {err.message}") from None
        finally:
            context.close()
        if screenshot_path is not None:
            screenshot_path = Path(screenshot_path)
            screenshot_path.parent.mkdir(parents=True, exist_ok=True)
            screenshot_path.write_bytes(png)

        requests = tuple(dict.fromkeys(requests))
        network, outside = classify_requests(requests, report_dir)
        images = tuple(dom["images"])
        broken = tuple(
            im["src"]
            for im in images
            if not im["complete"] or im["natural_width"] == 0 or im["natural_height"] == 0
        )
        return PageCheck(
            url=url,
            images=images,
            broken_images=broken,
            requests=requests,
            network_requests=network,
            outside_requests=outside,
            text_length=int(dom["textLength"]),
            num_headings=int(dom["numHeadings"]),
            num_tables=int(dom["numTables"]),
            num_figures=int(dom["numFigures"]),
            num_svg=int(dom["numSvg"]),
            num_video=int(dom["numVideo"]),
            page_width=int(dom["width"]),
            page_height=int(dom["height"]),
            console_errors=tuple(errors),
            screenshot_path=screenshot_path,
            screenshot_size=png_size(png),
            nonblank_fraction=nonblank_fraction(_decode_png(png)),
            text_layout=text_layout_problems(
                [(f"{b['text']}", b["box"]) for b in dom["textBoxes"]],
                float(dom["viewportWidth"]),
                node_ids=[int(b["index"]) for b in dom["textBoxes"]],
            ),
        )


def check_page(
    html_path: str | Path,
    *,
    screenshot_path: str | Path | None = None,
    width: int = 1280,
    timeout_s: float = 60.0,
    executable: str | None = None,
) -> PageCheck:
    """Open one page in a fresh headless Chromium and check it; see :class:`PageCheck`.

    ``timeout_s`` bounds the start-up and the check.
    """
    deadline = time.monotonic() + timeout_s
    with Chromium(executable, timeout_s=timeout_s, width=width) as browser:
        return browser.check(
            html_path,
            screenshot_path=screenshot_path,
            width=width,
            timeout_s=max(1.0, deadline - time.monotonic()),
        )


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: check pages, print what was seen as JSON, exit 1 if any has problems."""
    parser = argparse.ArgumentParser(prog="python tests/page_check.py", description=main.__doc__)
    parser.add_argument("pages", nargs="+", type=Path, help="HTML files to check")
    parser.add_argument(
        "--screenshot", type=Path, help="PNG path (one page) or folder for NN_<name>.png (several)"
    )
    parser.add_argument("--width", type=int, default=1280)
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args(argv)
    failed = False
    with Chromium(timeout_s=args.timeout, width=args.width) as browser:
        for number, page in enumerate(args.pages):
            shot = args.screenshot
            if shot is not None and len(args.pages) > 1:
                shot = shot / f"{number:02d}_{page.stem}.png"
            check = browser.check(
                page, screenshot_path=shot, width=args.width, timeout_s=args.timeout
            )
            problems = check.problems()
            failed |= bool(problems)
            print(json.dumps({**check.to_dict(), "problems": problems}, indent=2))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
