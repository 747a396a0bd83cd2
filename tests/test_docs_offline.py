"""The built docs render their equations without a network (MathJax bundled, not from a CDN).

One Sphinx build of docs/ (about 3 s of CPU, shared with tests/test_docs.py); its pages are searched for
any external URL a page would fetch (script, link, img, iframe sources),
and, where Debian's chromium is installed, one page with equations is
rendered by headless Chromium with every network request sent to a closed
port: MathJax must still turn its LaTeX into rendered math.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import tempfile
from html.parser import HTMLParser
from pathlib import Path

import pytest

from dracon.reports.chromium import FLAGS, find_chromium

NEEDED = ("sphinx", "myst_parser", "numpydoc")
HAVE = all(importlib.util.find_spec(m) for m in NEEDED) and importlib.util.find_spec("sphinx-mathjax-offline")

pytestmark = pytest.mark.skipif(not HAVE, reason="the docs extra is not installed (pip install -e '.[docs]')")


class _Fetched(HTMLParser):
    """Every URL a page loads by itself (not the links a reader may follow)."""

    LOADS = {"script": "src", "link": "href", "img": "src", "iframe": "src", "source": "src"}

    def __init__(self):
        super().__init__()
        self.urls = []

    def handle_starttag(self, tag, attrs):
        key = self.LOADS.get(tag)
        self.urls += [v for k, v in attrs if k == key and v]


@pytest.fixture(scope="module")
def html(docs_build):
    # The session's one build of docs/ (tests/conftest.py), shared with tests/test_docs.py.
    run, out = docs_build
    assert run.returncode == 0 and run.stderr == "", run.stderr
    return out


def test_pages_load_mathjax_from_their_own_static_folder(html):
    with_math = 0
    for page in html.rglob("*.html"):
        p = _Fetched()
        p.feed(page.read_text(encoding="utf-8"))
        external = [u for u in p.urls if re.match(r"(?i)^([a-z][a-z0-9+.-]*:)?//", u)]
        assert external == [], (page.name, external)
        mj = [u for u in p.urls if "mathjax" in u.lower()]
        if mj:
            with_math += 1
            assert all((page.parent / u.split("?")[0]).is_file() for u in mj), (page.name, mj)
    # The method page at least has equations (docs/method.md is written in LaTeX).
    assert with_math >= 1
    assert (html / "_static" / "mathjax" / "tex-chtml.js").is_file()


@pytest.mark.skipif(find_chromium() is None, reason="chromium not installed (CI installs Debian's chromium)")
def test_equations_render_without_a_network(html):
    page = html / "method.html"
    assert "\\(" in page.read_text(encoding="utf-8") or "\\[" in page.read_text(encoding="utf-8")
    with tempfile.TemporaryDirectory() as profile:
        # Every request through a proxy on a closed port: nothing can come from the network.
        argv = [find_chromium(), *FLAGS, f"--user-data-dir={profile}", "--proxy-server=127.0.0.1:9",
                "--virtual-time-budget=15000", "--dump-dom", page.as_uri()]
        dom = subprocess.run(argv, capture_output=True, text=True, timeout=120).stdout
    # MathJax replaced the LaTeX by its rendered output (CHTML containers), many of them.
    assert dom.count("<mjx-container") >= 10, dom[:300]
