"""The sweep report and a trial viewer in a real browser (headless Chromium, Debian's ``chromium``): no JavaScript
errors, nothing fetched from the network, the report's structure as a reader meets it (what went wrong and the
commands first, then the claims before any table of numbers, coloured verdict badges with their text, the scene
PNGs loaded, collapsible groups that printing opens, a print layout), screenshots that show the mesh (pixel
statistics of the 3D scene against the page background), and the viewer's image slider and colour selector change
the picture.

Without ``/usr/bin/chromium`` the tests skip with one line saying how to enable them, unless ``IPP_REQUIRE_BROWSER=1``
(``.ci/run`` sets it and installs chromium), which turns the skip into a failure. Screenshots (and the printed PDF)
are kept to look at in ``$IPP_SCREENSHOTS``, else ``/work/runs/screens/``, else a temporary folder when that is not
writable."""

from __future__ import annotations

import base64
import os
import re
from pathlib import Path

import numpy as np
import pytest
from _cdp import CHROMIUM, Browser
from _tiny_sweep import tiny_sweep
from matplotlib.image import imread

REQUIRE = "IPP_REQUIRE_BROWSER"
SCREENS = Path("/work/runs/screens")
PRINT_WIDTH = round(186 / 25.4 * 96)  # px: A4's 210 mm less report.css's @page margins (2 × 12 mm)
VERDICTS = {"holds": "holds", "fails": "fails", "inconclusive": "inconclusive", "construction": "by construction"}
"""A verdict badge's CSS class and its text (analysis.report_tables.VERDICT_CLASS): colour never alone."""


def require_chromium() -> None:
    """Skip (one line: how to enable) without chromium; fail instead when IPP_REQUIRE_BROWSER=1."""
    required = os.environ.get(REQUIRE, "")
    if required not in ("", "0", "1"):
        pytest.fail(f"{REQUIRE}={required!r}: expected 1 (a missing chromium fails) or 0 / unset (it skips)")
    if Path(CHROMIUM).is_file():
        return
    message = (f"{CHROMIUM} not found: apt-get install -y chromium to run the browser tests "
               f"({REQUIRE}=1 turns this skip into a failure; .ci/run sets it)")
    if required == "1":
        pytest.fail(message)
    pytest.skip(message)


def writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    """The screenshots' folder: $IPP_SCREENSHOTS, else /work/runs/screens, else a temporary one."""
    wanted = Path(os.environ["IPP_SCREENSHOTS"]) if os.environ.get("IPP_SCREENSHOTS") else SCREENS
    return wanted if writable(wanted) else tmp_path_factory.mktemp("screens")


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    require_chromium()  # before the tiny sweep: a skip costs nothing
    return tiny_sweep(tmp_path_factory) / "report"


@pytest.fixture(scope="module")
def browser():
    require_chromium()
    b = Browser()
    yield b
    b.close()


def settle(browser: Browser) -> None:
    """Wait until the page has drawn: two animation frames (plotly's WebGL scene redraws on the next one), then
    0.3 s for anything queued after them."""
    browser.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => setTimeout(r, 300))))")


def scene_pixels(browser: Browser, path: Path) -> np.ndarray:
    """(H, W, 3) RGB of the 3D scene's canvas in the screenshot at ``path``."""
    rect = browser.evaluate("(() => { const c = document.querySelector('#ipp-plot .gl-container canvas') || "
                            "document.querySelector('#ipp-plot canvas'); const r = c.getBoundingClientRect(); "
                            "return [r.left, r.top, r.width, r.height]; })()")
    left, top, width, height = (int(round(v)) for v in rect)
    image = imread(path)[..., :3]
    # the scene's own domain: the left two thirds of the figure (the curves are on the right)
    return image[top:top + height, left:left + int(width * 0.62)]


def coloured_fraction(pixels: np.ndarray) -> float:
    """Share of pixels with a saturated colour (the colour-mapped mesh), not the white / grey page and axes."""
    spread = pixels.max(axis=-1) - pixels.min(axis=-1)
    return float(np.mean(spread > 0.25))


def test_viewer_shows_the_mesh_and_the_slider_changes_it(report, browser, shots):
    (viewer,) = sorted(report.glob("viewer-*ipp*.html"))
    browser.events.clear()
    browser.open(viewer.as_uri(), "document.getElementById('ipp-plot') && document.getElementById('ipp-plot')"
                 ".dataset.state")
    settle(browser)  # WebGL draws after the restyle
    last = shots / "viewer_last_image_mean.png"
    browser.screenshot(last)
    n_images = browser.evaluate("Number(document.getElementById('ipp-image').max) + 1")
    assert n_images >= 2
    end = scene_pixels(browser, last)
    assert coloured_fraction(end) > 0.05, "the 3D scene shows no colour-mapped mesh"
    # the slider (as a user drags it: value + input event) to the first image
    state = browser.evaluate("(() => { const s = document.getElementById('ipp-image'); s.value = 0; "
                             "s.dispatchEvent(new Event('input')); return document.getElementById('ipp-plot')"
                             ".dataset.state; })()")
    assert state == "0:mean"
    settle(browser)
    first = shots / "viewer_first_image_mean.png"
    browser.screenshot(first)
    start = scene_pixels(browser, first)
    assert np.abs(start - end).mean() > 0.002, "moving the slider did not change the picture"
    cursor = browser.evaluate("document.getElementById('ipp-plot').layout.shapes[0].x0")
    assert cursor == pytest.approx(0.0)
    assert "image 0 /" in browser.evaluate("document.getElementById('ipp-label').textContent")
    # the colour selector: variance at the first image
    browser.evaluate("(() => { const c = document.getElementById('ipp-color'); c.value = 'variance'; "
                     "c.dispatchEvent(new Event('change')); return 1; })()")
    settle(browser)
    variance = shots / "viewer_first_image_variance.png"
    browser.screenshot(variance)
    assert np.abs(scene_pixels(browser, variance) - start).mean() > 0.002, "the colour selector changed nothing"
    assert browser.errors() == []
    assert {url.split(":")[0] for url in browser.requests()} <= {"file", "data", "blob"}


def full_page(browser: Browser, path: Path) -> None:
    """A screenshot of the whole page (beyond the viewport), at scale 1."""
    size = browser.call("Page.getLayoutMetrics", page=True)["cssContentSize"]
    clip = {"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1}
    data = browser.call("Page.captureScreenshot", page=True, format="png", captureBeyondViewport=True, clip=clip)
    path.write_bytes(base64.b64decode(data["data"]))


def open_report(browser: Browser, report: Path) -> None:
    browser.events.clear()
    browser.call("Emulation.setEmulatedMedia", page=True, media="screen")
    browser.open((report / "index.html").as_uri(),
                 "document.querySelectorAll('.js-plotly-plot .main-svg').length >= 2 && "
                 "Array.from(document.images).every(i => i.complete)")
    settle(browser)


def test_report_renders_offline_without_errors(report, browser, shots):
    open_report(browser, report)
    browser.screenshot(shots / "report_top.png")  # the first screen: problems, commands, the claims
    full_page(browser, shots / "report_full.png")
    assert browser.errors() == []
    assert {url.split(":")[0] for url in browser.requests()} <= {"file", "data", "blob"}
    plots = browser.evaluate("document.querySelectorAll('.js-plotly-plot').length")
    curves = browser.evaluate("Array.from(document.querySelectorAll('.js-plotly-plot')).map(p => p.data.length)")
    assert plots >= 2 and min(curves) >= 2  # curves (and bands) per group, paired differences
    links = browser.evaluate("Array.from(document.querySelectorAll('a[href^=\"viewer-\"]')).length")
    assert links == 2  # trial 0 of each group
    image = imread(shots / "report_top.png")[..., :3]
    assert image.std() > 0.05  # not a blank page


def test_report_structure_as_a_reader_meets_it(report, browser, shots):
    """Problems, then the commands, then the claims before the first table of numbers; verdict badges coloured
    and labelled; the scene PNG loaded and laid out; collapsible groups."""
    open_report(browser, report)
    order = browser.evaluate(
        "['.problems', 'pre.commands', 'table.claims', 'figure.scene img', 'table.summary', '.js-plotly-plot']"
        ".map(q => document.querySelector(q)).map((e, i, all) => i === 0 || !!(e && all[i - 1] && "
        "(all[i - 1].compareDocumentPosition(e) & Node.DOCUMENT_POSITION_FOLLOWING)))")
    assert order == [True] * 6, order
    first_table = browser.evaluate("document.querySelector('table').className")
    assert first_table == "claims"  # the claims are the first table on the page
    badges = browser.evaluate(
        "Array.from(document.querySelectorAll('.verdict')).map(b => [b.classList[1], b.textContent.trim(), "
        "getComputedStyle(b).color, getComputedStyle(b).backgroundColor])")
    assert badges and all(VERDICTS[kind] == text for kind, text, _, _ in badges)  # the text says it too
    colours = {kind: (color, background) for kind, _, color, background in badges}
    assert set(colours) >= {"inconclusive", "construction"}  # the tiny sweep: one trial per planner
    assert len(set(colours.values())) == len(colours)  # one colour pair per verdict
    assert all(background not in ("rgba(0, 0, 0, 0)", "transparent") for _, background in colours.values())
    images = browser.evaluate("Array.from(document.querySelectorAll('figure.scene img')).map(i => "
                              "[i.naturalWidth, i.naturalHeight, i.clientWidth])")
    assert len(images) == 1 and all(w >= 800 and h > 100 and 300 < shown <= w for w, h, shown in images)
    details = browser.evaluate("Array.from(document.querySelectorAll('details')).map(d => d.open)")
    assert len(details) >= 5 and any(details) and not all(details)  # groups open; by-construction, tracebacks closed
    summary = browser.evaluate("(() => { const d = document.querySelector('details:not([open])'); "
                               "d.querySelector('summary').click(); return d.open; })()")
    assert summary is True  # a click opens a closed group
    assert browser.errors() == []


def test_report_prints(report, browser, shots):
    """Print media: the navigation hidden, every group opened (the page's beforeprint handler), and a PDF of
    A4 pages (kept as report.pdf) with the badges' colours."""
    open_report(browser, report)
    browser.call("Emulation.setEmulatedMedia", page=True, media="print")
    browser.evaluate("(() => { dispatchEvent(new Event('beforeprint')); return 1; })()")
    settle(browser)
    assert browser.evaluate("getComputedStyle(document.querySelector('nav')).display") == "none"
    assert browser.evaluate("Array.from(document.querySelectorAll('details')).every(d => d.open)")
    # an A4 page's width inside report.css's margins (186 mm at 96 px per inch), the curves as drawn on screen
    browser.call("Emulation.setDeviceMetricsOverride", page=True, width=PRINT_WIDTH, height=1000, deviceScaleFactor=1,
                 mobile=False)
    settle(browser)
    full_page(browser, shots / "report_print.png")
    overflow = browser.evaluate("document.documentElement.scrollWidth")
    browser.call("Emulation.setDeviceMetricsOverride", page=True, width=1400, height=900, deviceScaleFactor=1,
                 mobile=False)
    assert overflow <= PRINT_WIDTH + 2, f"the printed page is {overflow} px wide, the paper {PRINT_WIDTH} px"
    pdf = base64.b64decode(browser.call("Page.printToPDF", page=True, timeout=120, printBackground=True,
                                        preferCSSPageSize=True)["data"])
    (shots / "report.pdf").write_bytes(pdf)
    assert pdf.startswith(b"%PDF")
    pages = re.findall(rb"/Type\s*/Page(?!s)", pdf)
    boxes = {tuple(round(float(v)) for v in box.split()) for box in re.findall(rb"/MediaBox\s*\[([^\]]+)\]", pdf)}
    assert len(pages) >= 2 and boxes == {(0, 0, 595, 842)}, (len(pages), boxes)  # A4 (report.css @page)
    assert browser.errors() == []
    browser.call("Emulation.setEmulatedMedia", page=True, media="screen")
