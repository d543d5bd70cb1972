"""The built documentation loads nothing from another host (``make docs`` first).

Every ``src`` and ``href`` of a ``script``, ``link`` or ``img`` tag of every page must be a
path inside the site (or a ``data:`` URI), and that path must exist; no stylesheet of the
site may pull a ``url(...)`` from another host. Then formulas, the theme and the gallery
render offline. Skipped, with a message, when ``docs/_build/html`` has not been built.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

SITE = Path(__file__).resolve().parents[1] / "docs" / "_build" / "html"
#: Tags whose resources a browser loads, and the attributes that name them.
LOADED = {"script": ("src",), "link": ("href",), "img": ("src", "srcset")}
_CSS_URL = re.compile(r"""url\(\s*['"]?([^'")\s]+)""")

pytestmark = pytest.mark.skipif(
    not (SITE / "index.html").is_file(),
    reason=f"the documentation is not built ({SITE} absent): run make docs first",
)


class _Refs(HTMLParser):
    """Collect (tag, attribute, value) of every loaded resource of one page."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.refs: list[tuple[str, str, str]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in LOADED.get(tag, ()) and value:
                urls = (
                    [part.split()[0] for part in value.split(",")] if name == "srcset" else [value]
                )
                self.refs += [(tag, name, u.strip()) for u in urls if u.strip()]


def _foreign(url: str) -> bool:
    """Whether ``url`` names another host (a scheme other than ``data:``, or ``//host``)."""
    parts = urlsplit(url)
    return bool(parts.netloc) or (bool(parts.scheme) and parts.scheme != "data")


def _pages() -> list[Path]:
    """The site's pages (not the theme's template fragments copied into ``_static``)."""
    return sorted(p for p in SITE.rglob("*.html") if "_static" not in p.relative_to(SITE).parts)


def test_no_page_loads_from_another_host() -> None:
    bad = []
    for page in _pages():
        parser = _Refs()
        parser.feed(page.read_text(encoding="utf-8", errors="replace"))
        for tag, attr, url in parser.refs:
            if _foreign(url):
                bad.append(f"{page.relative_to(SITE)}: <{tag} {attr}={url!r}>")
    assert not bad, f"{len(bad)} references to another host:\n" + "\n".join(bad[:20])


def test_every_loaded_resource_is_in_the_site() -> None:
    missing = []
    for page in _pages():
        parser = _Refs()
        parser.feed(page.read_text(encoding="utf-8", errors="replace"))
        for tag, attr, url in parser.refs:
            parts = urlsplit(url)
            if _foreign(url) or parts.scheme == "data" or not parts.path:
                continue
            target = (page.parent / unquote(parts.path)).resolve()
            if not target.exists():
                missing.append(f"{page.relative_to(SITE)}: <{tag} {attr}={url!r}>")
    assert not missing, f"{len(missing)} missing files:\n" + "\n".join(missing[:20])


def test_math_is_served_by_the_site() -> None:
    index = (SITE / "index.html").read_text(encoding="utf-8")
    assert "_static/mathjax/tex-chtml.js" in index
    assert (SITE / "_static" / "mathjax" / "tex-chtml.js").is_file()
    # The CommonHTML output's fonts, which the script loads relative to itself.
    assert any((SITE / "_static" / "mathjax" / "output" / "chtml" / "fonts").rglob("*.woff"))


def test_no_stylesheet_pulls_from_another_host() -> None:
    bad = []
    for css in sorted(SITE.rglob("*.css")):
        for url in _CSS_URL.findall(css.read_text(encoding="utf-8", errors="replace")):
            if _foreign(url):
                bad.append(f"{css.relative_to(SITE)}: url({url})")
    assert not bad, "\n".join(bad[:20])
