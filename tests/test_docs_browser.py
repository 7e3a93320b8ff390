"""The documentation site in a real browser: Debian's chromium, headless, driven by selenium.

The site is the one ``make docs`` builds (Sphinx, warnings as errors, the tutorial notebook
executed). ``.ci/run`` runs ``make docs`` first and points this test at it with
``COSIM_DOCS_HTML=docs/_build/html``; without that variable the test builds the site itself into a
temporary folder the same way (``python -m sphinx -W -n -E``), which takes a few minutes.

Checks what a reader would see: every page loads, every image decodes, every internal link leads to
a page that exists and, with a ``#fragment``, to an element of that page; no page scrolls sideways at
a laptop width (1280 px) or a narrow one (600 px). Also: the notebook's figures are in its page, and
every name of ``cosim.__all__`` has an API entry that shows its parameters.
"""

from __future__ import annotations

import inspect
import os
import subprocess
import sys
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from test_report_browser import _skip_or_fail, browser  # noqa: F401  (the shared chromium fixture)

import cosim

# chromium, and (without COSIM_DOCS_HTML) a Sphinx build in a child process
pytestmark = [pytest.mark.browser, pytest.mark.process]

ROOT = Path(__file__).resolve().parents[1]
WIDTHS = (1280, 600)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    given = os.environ.get("COSIM_DOCS_HTML")
    if given:
        html = Path(given)
        if not html.is_absolute():
            html = ROOT / html
        if not (html / "index.html").is_file():
            pytest.fail(f"COSIM_DOCS_HTML={given} has no index.html; run `make docs` first")
        return html
    try:
        import myst_nb  # noqa: F401
        import sphinx  # noqa: F401
    except ImportError:
        _skip_or_fail("the docs tools are not installed (pip install -e '.[docs]')")
    html = tmp_path_factory.mktemp("docs") / "html"
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "-n", "-E", "--keep-going", "-q", "-b", "html",
         "-d", str(html.parent / "doctrees"), str(ROOT / "docs"), str(html)],
        capture_output=True, text=True, cwd=ROOT, env={**os.environ, "COSIM_DOCS_EXECUTE": "force"},
    )
    assert proc.returncode == 0, f"the docs build failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return html


def _pages(site: Path) -> list[Path]:
    pages = sorted(p for p in site.rglob("*.html") if "_static" not in p.parts and "_sources" not in p.parts)
    assert len(pages) >= 15, pages
    return pages


@pytest.fixture(scope="module")
def visited(browser, site):  # noqa: F811
    """Every page at every width: what the browser saw (ids, links, images, widths)."""
    seen: dict[tuple[str, int], dict] = {}
    for width in WIDTHS:
        browser.set_window_size(width, 900)
        for page in _pages(site):
            browser.get(page.as_uri())
            info = browser.execute_script("""
                return {
                  ready: document.readyState,
                  title: document.title,
                  article: !!document.querySelector('article'),
                  ids: Array.from(document.querySelectorAll('[id]')).map(e => e.id),
                  links: Array.from(document.querySelectorAll('a[href]')).map(a => a.href),
                  images: Array.from(document.images).map(i => [i.getAttribute('src'), i.complete,
                                                                 i.naturalWidth, i.naturalHeight]),
                  client: document.documentElement.clientWidth,
                  scroll: document.documentElement.scrollWidth,
                  // content that sticks out past the window's right edge and is not inside its own box
                  // that scrolls sideways (a table's, a code block's): the theme makes the whole content
                  // column scroll at narrow widths and hides the page's overflow, which is not enough
                  cut: Array.from(document.querySelectorAll('article *')).filter(e => {
                    const r = e.getBoundingClientRect();
                    if (r.width === 0 || r.right <= document.documentElement.clientWidth + 1) return false;
                    const art = document.querySelector('article');
                    for (let p = e.parentElement; p && p !== art; p = p.parentElement) {
                      const o = getComputedStyle(p).overflowX;
                      if (o === 'auto' || o === 'scroll') return false;
                    }
                    return true;
                  }).slice(0, 5).map(e => e.tagName + '.' + e.className + ' ' + e.textContent.slice(0, 40)),
                };""")
            seen[(page.relative_to(site).as_posix(), width)] = info
    return seen


def test_every_page_loads(visited):
    for (page, _width), info in visited.items():
        assert info["ready"] == "complete", page
        assert info["article"], f"{page}: no article element (not a page of the site?)"
        assert "jitter-cosim" in info["title"], (page, info["title"])


def test_every_image_decodes(visited):
    count = 0
    for (page, width), info in visited.items():
        for src, complete, w, h in info["images"]:
            count += 1
            assert complete and w > 0 and h > 0, f"{page} at {width} px: image not decoded: {src}"
    assert count >= 10


def test_no_broken_internal_link(visited, site):
    ids = {page: set(info["ids"]) for (page, _), info in visited.items()}
    checked = 0
    for (page, width), info in visited.items():
        if width != WIDTHS[0]:
            continue
        for href in info["links"]:
            parts = urlsplit(href)
            if parts.scheme != "file":
                continue  # external links: not ours to check offline
            target = Path(unquote(parts.path))
            assert target.exists(), f"{page}: broken link {href}"
            checked += 1
            if parts.fragment and target.suffix == ".html":
                rel = target.resolve().relative_to(site.resolve()).as_posix()
                assert unquote(parts.fragment) in ids[rel], f"{page}: link to a missing anchor {href}"
    assert checked >= 100


@pytest.mark.parametrize("width", WIDTHS)
def test_no_page_scrolls_sideways(visited, width):
    for (page, w), info in visited.items():
        if w == width:
            assert info["scroll"] <= info["client"], (
                f"{page} scrolls sideways at {width} px: {info['scroll']} > {info['client']}")
            assert info["cut"] == [], f"{page} at {width} px: cut off at the right edge: {info['cut']}"


def test_the_notebook_ran_and_its_figures_are_in_its_page(visited, site):
    info = visited[("tutorial.html", WIDTHS[0])]
    figures = [src for src, *_ in info["images"] if src and (src.startswith("data:image/png")
                                                             or "_images/" in src)]
    assert len(figures) >= 2, info["images"]
    text = (site / "tutorial.html").read_text()
    # the executed cells' outputs: the run's status line and the pivoted N table
    assert "ok 40000 steps" in text and "ctrl.N" in text


def test_every_public_name_has_an_api_entry_with_its_parameters(site):
    api = (site / "api.html").read_text()
    for name in cosim.__all__:
        obj = getattr(cosim, name)
        anchor = f'id="cosim.{name}"'
        assert anchor in api, f"no API entry for cosim.{name}"
        entry = api.split(anchor, 1)[1].split('<dl class="py ', 1)[0]  # up to the next API entry
        init = obj.__init__ if isinstance(obj, type) else obj
        params = [p for p in inspect.signature(init).parameters if p not in ("self", "cls", "args", "kwargs")]
        if params:  # a dataclass documents its fields as Attributes (as test_api_docstrings accepts)
            assert "Parameters" in entry or "Attributes" in entry, f"cosim.{name}: no Parameters on its entry"
        for p in params:
            # numpydoc renders each documented parameter as <dt><strong>name</strong>
            shown = any(f"<strong>{star}{p}</strong>" in entry for star in ("", "*", "**"))  # **options
            assert shown, f"cosim.{name}: parameter {p!r} not shown"
