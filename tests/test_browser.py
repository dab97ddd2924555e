"""The sweep report and a trial viewer in a real browser (headless Chromium, Debian's ``chromium``; .ci/run installs
it when missing): no JavaScript errors, nothing fetched from the network, screenshots that show the mesh (pixel
statistics of the 3D scene against the page background), and the image slider and colour selector change the
picture. Screenshots are kept in $IPP_SCREENSHOTS (default results/screenshots/) to look at."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from _cdp import CHROMIUM, Browser
from _tiny_sweep import ROOT, tiny_sweep
from matplotlib.image import imread

SHOTS = Path(os.environ.get("IPP_SCREENSHOTS", ROOT / "results" / "screenshots"))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    if not Path(CHROMIUM).is_file():
        pytest.fail(f"{CHROMIUM} not found: the browser tests need Debian's chromium (apt-get install -y chromium; "
                    ".ci/run installs it)")
    SHOTS.mkdir(parents=True, exist_ok=True)
    return tiny_sweep(tmp_path_factory) / "report"


@pytest.fixture(scope="module")
def browser():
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


def test_viewer_shows_the_mesh_and_the_slider_changes_it(report, browser):
    (viewer,) = sorted(report.glob("viewer-*ipp*.html"))
    browser.events.clear()
    browser.open(viewer.as_uri(), "document.getElementById('ipp-plot') && document.getElementById('ipp-plot')"
                 ".dataset.state")
    settle(browser)  # WebGL draws after the restyle
    last = SHOTS / "viewer_last_image_mean.png"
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
    first = SHOTS / "viewer_first_image_mean.png"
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
    variance = SHOTS / "viewer_first_image_variance.png"
    browser.screenshot(variance)
    assert np.abs(scene_pixels(browser, variance) - start).mean() > 0.002, "the colour selector changed nothing"
    assert browser.errors() == []
    assert {url.split(":")[0] for url in browser.requests()} <= {"file", "data", "blob"}


def test_report_renders_offline_without_errors(report, browser):
    browser.events.clear()
    browser.call("Emulation.setDeviceMetricsOverride", page=True, width=1400, height=2600, deviceScaleFactor=1,
                 mobile=False)
    browser.open((report / "index.html").as_uri(),
                 "document.querySelectorAll('.js-plotly-plot .main-svg').length >= 2")
    settle(browser)
    shot = SHOTS / "report_index.png"
    browser.screenshot(shot)
    assert browser.errors() == []
    assert {url.split(":")[0] for url in browser.requests()} <= {"file", "data", "blob"}
    plots = browser.evaluate("document.querySelectorAll('.js-plotly-plot').length")
    curves = browser.evaluate("Array.from(document.querySelectorAll('.js-plotly-plot')).map(p => p.data.length)")
    assert plots >= 2 and min(curves) >= 2  # curves (and bands) per group, paired differences
    links = browser.evaluate("Array.from(document.querySelectorAll('a[href^=\"viewer-\"]')).length")
    assert links == 2  # trial 0 of each group
    image = imread(shot)[..., :3]
    assert image.std() > 0.05  # not a blank page
    browser.call("Emulation.setDeviceMetricsOverride", page=True, width=1400, height=900, deviceScaleFactor=1,
                 mobile=False)
