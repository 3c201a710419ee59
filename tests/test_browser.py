"""The headless-Chromium page checker, on synthetic pages written to tmp_path.

Every browser test is a real Chromium run (no skip when it is missing: .ci/run installs it, and
find_chromium's error says how). References are independent of the checker: image sizes come
from PIL reading the PNGs we wrote, page geometry from the CSS we wrote, and each negative control
must be caught as exactly the kind of problem it plants.
"""

import base64
import io
import os
import time

import matplotlib

import bayes_gpdm  # noqa: F401  (float64 + XLA flag before anything else)

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import page_check as browser  # noqa: E402
import pytest  # noqa: E402
from page_check import (  # noqa: E402
    BrowserError,
    Chromium,
    check_page,
    classify_requests,
    find_chromium,
    nonblank_fraction,
    png_size,
)
from PIL import Image  # noqa: E402

from bayes_gpdm.errors import BayesGPDMError  # noqa: E402


def _figure_png() -> bytes:
    """A small matplotlib figure as PNG bytes (100 x 75 pixels at dpi 50)."""
    fig, ax = plt.subplots(figsize=(2.0, 1.5), dpi=50)
    ax.plot([0, 1, 2], [0, 1, 0], color="C1")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=50)
    plt.close(fig)
    return buf.getvalue()


def _write_png_file(path, height=30, width=40):
    path.parent.mkdir(parents=True, exist_ok=True)
    rgb = np.zeros((height, width, 3))
    rgb[..., 0] = np.linspace(0, 1, width)
    rgb[..., 2] = np.linspace(1, 0, height)[:, None]
    mpimg.imsave(path, rgb)
    return path


def _kinds(problems):
    return {p.split(":", 1)[0] for p in problems}


PARAGRAPHS = "<p>Posterior of the GPDM hyperparameters on the walk.</p><p>Second paragraph.</p>"


def _page(body, head=""):
    return f"<!doctype html><html><head><meta charset=utf-8>{head}</head><body>{body}</body></html>"


# ------------------------------------------------------------------------------------------
# Pure helpers (no browser)
# ------------------------------------------------------------------------------------------


def test_classify_requests_schemes_and_folder(tmp_path):
    report = tmp_path / "report"
    (report / "img").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (report / "link").symlink_to(tmp_path / "elsewhere")
    inside = (report / "img" / "a.png").as_uri()
    urls = [
        (report / "index.html").as_uri(),
        inside,
        inside,  # repeats listed once
        "data:image/png;base64,AAAA",
        "blob:file:///abc",
        "about:blank",
        "http://127.0.0.1:9/x.png",
        "https://example.com/a.css",
        "wss://example.com/socket",
        (report / ".." / "elsewhere" / "b.png").as_uri(),
        (report / "link" / "c.png").as_uri(),  # a symlink out of the folder is outside
        "file:///home/someone/d%20e.png",
    ]
    network, outside = classify_requests(urls, report)
    assert network == (
        "http://127.0.0.1:9/x.png",
        "https://example.com/a.css",
        "wss://example.com/socket",
    )
    real = tmp_path.resolve()
    assert outside == (
        str(real / "elsewhere" / "b.png"),
        str(real / "elsewhere" / "c.png"),
        "/home/someone/d e.png",
    )


def test_png_size_matches_pil_and_rejects_non_png(tmp_path):
    data = _figure_png()
    assert png_size(data) == Image.open(io.BytesIO(data)).size == (100, 75)
    path = _write_png_file(tmp_path / "a.png", height=13, width=29)
    assert png_size(path.read_bytes()) == Image.open(path).size == (29, 13)
    with pytest.raises(BrowserError, match="not a PNG"):
        png_size(b"GIF89a" + bytes(30))


def test_text_layout_problems_on_hand_made_boxes():
    from page_check import text_layout_problems

    ok = [("a", (0, 0, 50, 10)), ("b", (50, 0, 90, 10)), ("c", (0, 10, 90, 20))]  # touching
    assert text_layout_problems(ok, 100) == ()
    bad = text_layout_problems([("a", (0, 0, 50, 10)), ("b", (40, 5, 90, 15))], 100)
    assert bad == ("'a' overlaps 'b' (10 x 5 px)",)
    # the lines of one text node are not compared with each other
    lines = [("long", (0, 0, 90, 12)), ("long", (0, 9, 40, 21))]  # line boxes may overlap
    assert text_layout_problems(lines, 100, node_ids=[7, 7]) == ()
    assert text_layout_problems(lines, 100, node_ids=[7, 8]) != ()
    cut = text_layout_problems([("wide", (-5, 0, 120, 10)), ("ok", (0, 20, 99, 30))], 100)
    assert cut == ("'wide' is cut at the width 100 px (x -5 to 120)",)
    assert "cut at the height" in text_layout_problems([("low", (0, 95, 10, 105))], 100, 100)[0]


def test_figure_text_boxes_catch_planted_overlaps_and_cuts():
    """Matplotlib's own text extents: a note over a neighbour's title, a label past the edge."""
    from matplotlib.figure import Figure
    from page_check import figure_text_boxes, text_layout_problems

    fig = Figure(figsize=(6, 2))
    fig.subplots_adjust(left=0.1, right=0.95, bottom=0.25, top=0.8, wspace=0.4)
    a, b = fig.subplots(1, 2)
    a.set_title("left")
    b.set_title("right")
    boxes, w, h = figure_text_boxes(fig)
    assert (w, h) == (600.0, 200.0)
    assert {"left", "right"} <= {t for t, _ in boxes}
    assert text_layout_problems(boxes, w, h) == ()
    a.text(0.6, 1.04, "a long note that runs into the other title", transform=a.transAxes)
    b.set_xlabel("a label far too long for its panel at this width")
    problems = text_layout_problems(*figure_text_boxes(fig))
    assert any("overlaps 'right'" in p or "'right' overlaps" in p for p in problems), problems
    assert any("is cut at the width 600 px" in p for p in problems), problems


def test_nonblank_fraction_closed_form():
    img = np.full((10, 20, 3), 255, dtype=np.uint8)
    assert nonblank_fraction(img) == 0.0
    img[2:5, 3:8] = (0, 0, 0)  # 15 black pixels
    img[0, 0] = (255, 255, 254)  # differs in one channel only
    assert nonblank_fraction(img) == pytest.approx(16 / 200)
    # the background is the modal colour, not white
    dark = np.zeros((4, 4, 3), dtype=np.uint8)
    dark[0, :2] = 200
    assert nonblank_fraction(dark) == pytest.approx(2 / 16)
    with pytest.raises(BrowserError, match="height, width, channels"):
        nonblank_fraction(np.zeros((4, 4)))


def test_find_chromium_env_and_missing(tmp_path, monkeypatch):
    fake = tmp_path / "my-chrome"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setenv(browser.CHROMIUM_ENV, str(fake))
    assert find_chromium() == str(fake)
    monkeypatch.setenv(browser.CHROMIUM_ENV, str(tmp_path / "nope"))
    with pytest.raises(BayesGPDMError, match="BAYES_GPDM_CHROMIUM"):
        find_chromium()
    monkeypatch.delenv(browser.CHROMIUM_ENV)
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    with pytest.raises(BrowserError, match="apt-get install"):
        find_chromium()


# ------------------------------------------------------------------------------------------
# Real Chromium runs
# ------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def chromium():
    with Chromium() as b:  # fails (not skips) with find_chromium's message if none is installed
        yield b


def test_good_page_has_no_problems(tmp_path):
    """A self-contained page: heading, table, paragraphs, a data-URI and a sibling PNG."""
    fig = _figure_png()
    sibling = _write_png_file(tmp_path / "figures" / "panel.png", height=30, width=40)
    data_uri = "data:image/png;base64," + base64.b64encode(fig).decode()
    body = (
        "<h1>Walk report</h1>"
        + PARAGRAPHS
        + "<table><tr><th>model</th><th>RMSE</th></tr><tr><td>GPDM</td><td>0.12</td></tr></table>"
        + f'<figure><img src="{data_uri}" alt="fig"></figure>'
        + '<img src="figures/panel.png" alt="panel">'
        + '<div style="height: 2000px; border-left: 4px solid #369">tall</div>'
    )
    html = tmp_path / "index.html"
    html.write_text(_page(body, "<style>body { margin: 0 }</style>"))
    shot = tmp_path / "shots" / "page.png"

    check = check_page(html, screenshot_path=shot, timeout_s=60)

    assert not check.problems(), check.problems()
    assert check.url == html.resolve().as_uri()
    sizes = [(im["natural_width"], im["natural_height"]) for im in check.images]
    assert sizes == [Image.open(io.BytesIO(fig)).size, Image.open(sibling).size]
    assert all(im["complete"] for im in check.images)
    assert check.images[0]["src"] == data_uri[: browser.SRC_PREFIX]
    assert check.images[1]["src"] == sibling.resolve().as_uri()
    assert check.broken_images == check.network_requests == check.outside_requests == ()
    assert sibling.resolve().as_uri() in check.requests
    assert (check.num_headings, check.num_tables, check.num_figures) == (1, 1, 1)
    assert check.text_length >= len("Walk report")
    assert check.console_errors == ()
    # full page, not the 800-pixel viewport: the 2000 px div alone is taller than that
    assert check.page_height > 2000
    assert check.screenshot_path == shot and shot.is_file()
    assert check.screenshot_size == Image.open(shot).size == (1280, check.page_height)
    assert check.nonblank_fraction > 1e-3


def _negative_cases(tmp_path):
    """(name, html, must-have problem kinds, allowed extra kinds, field, value it must hold)."""
    elsewhere = _write_png_file(tmp_path / "elsewhere" / "x.png")
    return [
        (
            "http image",
            _page("<h1>t</h1>" + PARAGRAPHS + '<img src="http://127.0.0.1:9/x.png">'),
            {"network request", "broken image"},
            {"console error"},
            ("network_requests", "http://127.0.0.1:9/x.png"),
        ),
        (
            "remote stylesheet",
            _page(PARAGRAPHS, '<link rel="stylesheet" href="https://example.com/a.css">'),
            {"network request"},
            {"console error"},
            ("network_requests", "https://example.com/a.css"),
        ),
        (
            "websocket",
            _page(PARAGRAPHS + "<script>new WebSocket('ws://127.0.0.1:9/socket')</script>"),
            {"network request"},
            {"console error"},
            ("network_requests", "ws://127.0.0.1:9/socket"),
        ),
        (
            "missing local image",
            _page(PARAGRAPHS + '<img src="figures/missing.png">'),
            {"broken image"},
            {"console error"},  # Chromium also logs the failed load
            ("broken_images", None),
        ),
        (
            "absolute path outside the folder",
            _page(PARAGRAPHS + f'<img src="{elsewhere.resolve().as_uri()}">'),
            {"file outside the report folder", "broken image"},  # recorded and failed
            {"console error"},  # Chromium also logs the blocked load
            ("outside_requests", str(elsewhere.resolve())),
        ),
        (
            "script error",
            _page(PARAGRAPHS + "<script>undefinedFunction();</script>"),
            {"console error"},
            set(),
            ("console_errors", "undefinedFunction"),
        ),
        (
            "console.error",
            _page(PARAGRAPHS + "<script>console.error('plot failed', 3)</script>"),
            {"console error"},
            set(),
            ("console_errors", "plot failed 3"),
        ),
        (
            "empty page",
            _page(""),
            {"no content", "blank screenshot"},
            set(),
            ("text_length", 0),
        ),
        (
            "overlapping text",
            _page(
                PARAGRAPHS + '<div style="position: relative; height: 40px">'
                '<span style="position: absolute; left: 0">draws without a value</span>'
                '<span style="position: absolute; left: 40px">mean contact duration</span></div>'
            ),
            {"text layout"},
            set(),
            ("text_layout", "'draws without a value' overlaps 'mean contact duration'"),
        ),
        (
            "text cut at the width",
            _page(PARAGRAPHS + '<p style="white-space: nowrap">' + "cycle persistence " * 200),
            {"text layout"},
            set(),
            ("text_layout", "is cut at the width 1280 px"),
        ),
    ]


def test_negative_controls_are_caught(tmp_path, chromium):
    """Each planted fault is reported as its own kind of problem, and nothing unrelated."""
    for name, html, must, may, (field, value) in _negative_cases(tmp_path):
        folder = tmp_path / name.replace(" ", "_")
        folder.mkdir()
        (folder / "index.html").write_text(html)
        check = chromium.check(folder / "index.html", timeout_s=30)
        kinds = _kinds(check.problems())
        assert must <= kinds <= must | may, (name, check.problems())
        got = getattr(check, field)
        if value is None:
            assert got, (name, field)
        elif isinstance(got, tuple):
            assert any(value in item for item in got), (name, field, got)
        else:
            assert got == value, (name, field, got)
    # a missing local image is broken but never a network request
    missing = tmp_path / "missing_local_image" / "index.html"
    check = chromium.check(missing, timeout_s=30)
    assert check.network_requests == () and check.broken_images[0].endswith("figures/missing.png")


def test_bad_input_is_a_clear_error(tmp_path, chromium):
    with pytest.raises(BayesGPDMError, match="no page to check"):
        chromium.check(tmp_path / "nope.html")


def test_hung_page_times_out_and_leaves_nothing_behind(tmp_path):
    """A page that never finishes loading must not hang the suite, nor leak processes/files."""
    html = tmp_path / "index.html"
    html.write_text(_page(PARAGRAPHS + "<script>while (true) {}</script>"))
    b = Chromium(timeout_s=60)
    pid, temp_dir = b.pid, b.temp_dir
    assert temp_dir.is_dir()
    t0 = time.monotonic()
    try:
        with pytest.raises(BrowserError, match="timed out"):
            b.check(html, timeout_s=2)
    finally:
        b.close()
    assert time.monotonic() - t0 < 20
    assert not temp_dir.exists()
    assert b.pid is None
    # the whole process group is gone, once init has reaped the renderers' zombies (~1 s here)
    with pytest.raises(ProcessLookupError):
        for _ in range(100):
            os.killpg(pid, 0)
            time.sleep(0.05)
    with pytest.raises(BrowserError, match="closed"):
        b.check(html)
