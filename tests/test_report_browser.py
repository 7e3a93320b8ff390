"""report.html in a real browser: Debian's chromium, headless, driven through chromium-driver by selenium.

Checks what a person would see: the page renders, every <img> decoded (naturalWidth > 0), no table
is wider than the page and the page does not scroll sideways, at a laptop width and a narrow one.
CI installs chromium and chromium-driver (.ci/run) and sets COSIM_REQUIRE_BROWSER=1, so there the
test fails instead of skipping; `make test` installs them where it can.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from test_report import write_run

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


def _skip_or_fail(why: str) -> None:
    if os.environ.get("COSIM_REQUIRE_BROWSER") == "1":
        pytest.fail(f"COSIM_REQUIRE_BROWSER=1 but {why}")
    pytest.skip(why)


@pytest.fixture(scope="module")
def browser():
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        _skip_or_fail("selenium is not installed (pip install -e '.[test]')")
    if not (CHROMIUM and DRIVER):
        _skip_or_fail("chromium and chromium-driver are not installed "
                      "(apt-get install chromium chromium-driver)")
    profile = tempfile.mkdtemp(prefix="cosim-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-dev-shm-usage",
                f"--user-data-dir={profile}"):
        opts.add_argument(arg)
    driver = webdriver.Chrome(service=Service(DRIVER), options=opts)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture(scope="module")
def page(tmp_path_factory) -> Path:
    from cosim.study.report import write_report

    base = tmp_path_factory.mktemp("browser")
    runs = [write_run(base / "runs" / n, n != "frozen_with_a_long_name_that_widens_tables")
            for n in ("adaptive", "frozen_with_a_long_name_that_widens_tables")]
    runs.append(write_run(base / "runs" / "short", True, stop=12.0, status="failed"))
    return write_report(runs, base / "out", failures={"lost": "worker process died " * 8})


@pytest.mark.parametrize("width", [1280, 600])
def test_report_renders_images_decode_and_nothing_overflows(browser, page, width):
    browser.set_window_size(width, 900)
    browser.get(page.as_uri())
    assert browser.execute_script("return document.readyState") == "complete"
    assert browser.title == "Report: adaptive, frozen_with_a_long_name_that_widens_tables, short"
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight])")
    assert len(images) >= 5
    for alt, complete, w, h in images:
        assert complete and w > 0 and h > 0, f"image not decoded: {alt}"
    # open every <details> so hidden tables are laid out and measured too
    browser.execute_script("document.querySelectorAll('details').forEach(d => d.open = true)")
    page_width = browser.execute_script("return document.documentElement.clientWidth")
    scroll_width = browser.execute_script("return document.documentElement.scrollWidth")
    assert scroll_width <= page_width, f"the page scrolls sideways: {scroll_width} > {page_width}"
    boxes = browser.execute_script("""
        return Array.from(document.querySelectorAll('table')).map(t => {
            const box = t.parentElement.getBoundingClientRect();
            return [t.parentElement.className, box.right, t.getBoundingClientRect().width];
        })""")
    assert len(boxes) >= 4
    for cls, right, _ in boxes:
        assert cls == "scroll", "every table sits in its own scrolling box"
        assert right <= page_width + 0.5, f"a table box ends at {right} px on a {page_width} px page"
    # the summary comes first: the headline table is the first table on the page
    first = browser.execute_script("return document.querySelector('h2').textContent")
    assert first == "Headline metrics"
