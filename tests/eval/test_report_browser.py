"""The report in a real browser: headless Chromium driven over the DevTools Protocol.

Chromium is Debian's ``chromium`` package (``make browser-deps`` installs it when it may). The
test loads a generated report, and checks what a reader would notice: a request that failed,
a console error, a missing section, a figure not laid out, a blank page. It keeps one
screenshot under ``artifacts/`` (gitignored) for a person to look at.
"""

import re
from pathlib import Path

import numpy as np
import pytest

from mmv.eval.pdf import find_chromium, print_pdf
from mmv.eval.report_page import SECTION_TITLES

from .cdp import Browser

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
CHROMIUM = find_chromium()
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium not found on PATH: run `make browser-deps` (as root it "
    "installs Debian's chromium package) or `sudo apt-get install -y chromium`")
# A rendered page of text, tables and plots on white has a grey-level standard deviation of
# tens; a blank (all white or all black) one has zero.
MIN_PIXEL_STD = 10.0


@pytest.fixture(scope="module")
def loaded(demo_report, tmp_path_factory):
    folder = tmp_path_factory.mktemp("browser")
    page = folder / "report.html"
    page.write_text(demo_report, encoding="utf-8")
    browser = Browser(CHROMIUM, str(folder / "profile"))
    try:
        for domain in ("Page", "Runtime", "Network", "Log"):
            browser.page(f"{domain}.enable")
        browser.page("Page.navigate", url=page.as_uri())
        browser.wait_event("Page.loadEventFired", timeout_s=60)
        yield browser, page
    finally:
        browser.close()


def _events(browser, name):
    return [e["params"] for e in browser.events if e.get("method") == name]


@needs_chromium
def test_no_failed_request_and_only_the_page_itself(loaded):
    browser, page = loaded
    assert _events(browser, "Network.loadingFailed") == []
    urls = [e["request"]["url"] for e in _events(browser, "Network.requestWillBeSent")]
    assert urls and all(u == page.as_uri() or u.startswith("data:") for u in urls), urls


@needs_chromium
def test_no_console_error(loaded):
    browser, _ = loaded
    assert browser.evaluate("document.readyState") == "complete"
    errors = [e for e in _events(browser, "Runtime.consoleAPICalled") if e["type"] == "error"]
    errors += _events(browser, "Runtime.exceptionThrown")
    errors += [e for e in _events(browser, "Log.entryAdded") if e["entry"]["level"] == "error"]
    assert errors == []


@needs_chromium
def test_every_section_heading(loaded):
    browser, _ = loaded
    headings = browser.evaluate("Array.from(document.querySelectorAll('h2'), h => h.innerText)")
    assert [re.sub(r"^\d+\.\s*", "", h) for h in headings] == list(SECTION_TITLES)


@needs_chromium
def test_every_figure_is_laid_out(loaded):
    # The figures are inline SVG: each one parsed as SVG (not as unknown HTML), with a size.
    browser, _ = loaded
    figures = browser.evaluate(
        "Array.from(document.querySelectorAll('svg'), s => [s instanceof SVGSVGElement, "
        "s.getBoundingClientRect().width, s.getBoundingClientRect().height])")
    assert len(figures) >= 6
    assert all(ok and w > 0 and h > 0 for ok, w, h in figures), figures


@needs_chromium
def test_screenshot_is_not_blank(loaded):
    import cv2

    browser, _ = loaded
    height = browser.page("Page.getLayoutMetrics")["cssContentSize"]["height"]
    browser.page("Emulation.setDeviceMetricsOverride", width=1200, height=int(height),
                 deviceScaleFactor=1, mobile=False)
    shot = browser.page("Page.captureScreenshot", format="png", captureBeyondViewport=True)
    import base64

    png = base64.b64decode(shot["data"])
    grey = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE).astype(float)
    assert grey.shape[0] > 2000 and grey.shape[1] == 1200
    assert grey.std() > MIN_PIXEL_STD
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "report_demo.png").write_bytes(png)


@needs_chromium
def test_print_to_pdf(demo_report, tmp_path):
    html_path = tmp_path / "report.html"
    html_path.write_text(demo_report, encoding="utf-8")
    pdf = tmp_path / "out" / "report.pdf"
    print_pdf(html_path, pdf)
    data = pdf.read_bytes()
    assert data.startswith(b"%PDF-") and data.count(b"/Type /Page") >= 2


# The width a report must fit, CSS pixels: a laptop's browser window.
PAGE_WIDTH_PX = 1280
ARM = Path(__file__).resolve().parents[2] / "data" / "regression_arm"


@pytest.fixture(scope="module")
def arm_report(tmp_path_factory) -> str:
    """The report of an arm's capture as `mmv import` writes one: every station in one group
    (here the 12 of data/regression_arm, symmetric 8x6 board), one view refused."""
    import json
    import shutil

    import cv2

    from mmv.eval.report import build_report

    folder = tmp_path_factory.mktemp("arm") / "d"
    shutil.copytree(ARM, folder, ignore=shutil.ignore_patterns("reference"))
    raw = json.loads((folder / "dataset.json").read_text())
    stations = [s for g in raw["groups"] for s in g["stations"]]
    raw["groups"] = [{"stations": stations}]
    (folder / "dataset.json").write_text(json.dumps(raw))
    blank = folder / stations[5]["image"]
    cv2.imwrite(str(blank), np.full_like(cv2.imread(str(blank), cv2.IMREAD_GRAYSCALE), 128))
    return build_report(folder, methods=["park", "bm"])


def _overflow(html: str, folder: Path) -> tuple[int, list]:
    """At a PAGE_WIDTH_PX viewport: the document's scroll width, and every table (its
    section, right edge and its section's right edge) that reaches past its section."""
    page = folder / "report.html"
    page.write_text(html, encoding="utf-8")
    browser = Browser(CHROMIUM, str(folder / "profile"), width=PAGE_WIDTH_PX, height=900)
    try:
        browser.page("Page.enable")
        browser.page("Emulation.setDeviceMetricsOverride", width=PAGE_WIDTH_PX, height=900,
                     deviceScaleFactor=1, mobile=False)
        browser.page("Page.navigate", url=page.as_uri())
        browser.wait_event("Page.loadEventFired", timeout_s=60)
        width = browser.evaluate("document.documentElement.scrollWidth")
        wide = browser.evaluate(
            "Array.from(document.querySelectorAll('table'), t => [t.closest('section').id, "
            "t.getBoundingClientRect().right, t.closest('section').getBoundingClientRect()"
            ".right]).filter(([s, r, limit]) => r > limit + 0.5)")
    finally:
        browser.close()
    return width, wide


@needs_chromium
@pytest.mark.parametrize("which", ["pan/tilt", "arm"])
def test_the_page_fits_a_1280_px_window(which, demo_report, arm_report, tmp_path):
    # An arm's one group of 12 stations once gave a screening table of 35 columns that pushed
    # its verdict out of view; every table must now fit its section.
    width, wide = _overflow(demo_report if which == "pan/tilt" else arm_report, tmp_path)
    assert width <= PAGE_WIDTH_PX and wide == []
