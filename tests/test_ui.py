"""api/ui.py: ``/``, ``/ui``, ``/docs``, ``/redoc`` and the packaged static files.

Routing details in-process; the pages themselves run in a real browser in
tests/test_ui_browser.py. Here: the pages and every asset they load come from this
service (no outside URL in them), they need no token while the API still does, and the
vendored libraries carry their licences.
"""

from __future__ import annotations

import re
import tomllib
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import urljoin, urlsplit

import pytest
from framegraph_service.ui import STATIC_DIR, ui_open_paths

from tests.api_helpers import REPO, expect_error, make_client

PAGES = ["/", "/ui", "/docs", "/redoc", "/docs/oauth2-redirect"]


class _Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs: list[str] = []
        self.importmaps: list[str] = []
        self._in_importmap = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("src", "href", "spec-url"):
            if a.get(key):
                self.refs.append(a[key])
        self._in_importmap = tag == "script" and a.get("type") == "importmap"

    def handle_data(self, data):
        if self._in_importmap:
            self.importmaps.append(data)

    def handle_endtag(self, tag):
        self._in_importmap = False


def refs(html: str) -> _Refs:
    p = _Refs()
    p.feed(html)
    return p


@pytest.fixture(scope="module")
def client():
    with make_client(token="w-secret", read_token="r-secret") as c:
        yield c


@pytest.mark.parametrize("path", PAGES)
def test_pages_are_open_and_html(client, path):
    r = client.get(path)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/html")


def test_api_still_needs_the_token(client):
    expect_error(client.get("/transforms"), 401, "unauthorized")
    expect_error(client.get("/graph.svg"), 401, "unauthorized")
    expect_error(client.get("/static/not-a-file.js"), 401, "unauthorized")
    r = client.get("/transforms", headers={"Authorization": "Bearer r-secret"})
    assert r.status_code == 200


def test_root_links_the_pages(client):
    links = refs(client.get("/").text).refs
    for target in ("/ui", "/docs", "/redoc", "/graph.svg"):
        assert target in links, links


@pytest.mark.parametrize("path", ["/ui", "/docs", "/redoc"])
def test_pages_load_only_local_assets_that_exist(client, path):
    page = client.get(path)
    found = refs(page.text)
    urls = list(found.refs)
    for m in found.importmaps:
        urls += re.findall(r'"(\.?/[^"]+)"', m)
    assert urls, f"{path} loads nothing?"
    for ref in urls:
        if ref.startswith("data:"):
            continue
        parts = urlsplit(ref)
        assert not parts.scheme and not parts.netloc, f"{path} loads {ref} from outside"
        url = urljoin(f"http://test{path}", ref)
        if url.endswith("/"):
            continue  # an import-map prefix
        r = client.get(url)
        assert r.status_code == 200, (path, ref, r.status_code)


def test_docs_pages_use_no_cdn_or_outside_validator(client):
    for path in ("/docs", "/redoc"):
        text = client.get(path).text
        assert "http://" not in text and "https://" not in text, (path, text)
    assert '"validatorUrl": null' in client.get("/docs").text


def test_ui_page_allows_only_its_own_origin(client):
    csp = client.get("/ui").headers["content-security-policy"]
    assert "default-src 'self'" in csp and "connect-src 'self'" in csp
    assert "script-src 'self' 'sha256-" in csp  # the inline import map, by its hash only


def test_every_static_file_is_served_and_open(client):
    files = [p for p in STATIC_DIR.rglob("*") if p.is_file()]
    assert len(files) > 10
    for p in files:
        rel = p.relative_to(STATIC_DIR).as_posix()
        assert f"/static/{rel}" in ui_open_paths()
        r = client.get(f"/static/{rel}")
        assert r.status_code == 200, rel
        assert r.content == p.read_bytes(), rel


def test_static_paths_cannot_escape_the_directory(client):
    for path in ("/static/../app.py", "/static/%2e%2e/app.py", "/static/ui/../../app.py"):
        r = client.get(path)
        assert r.status_code in (401, 404), (path, r.status_code)
        assert b"create_app" not in r.content


def test_vendored_libraries_carry_their_licences():
    vendor = STATIC_DIR / "vendor"
    assert "MIT License" in (vendor / "three" / "LICENSE").read_text()
    assert "Apache License" in (vendor / "swagger-ui" / "LICENSE").read_text()
    assert "MIT" in (vendor / "redoc" / "LICENSE").read_text()
    readme = (vendor / "README.md").read_text()
    for package in ("three", "swagger-ui-dist", "redoc"):
        assert f"`{package}`" in readme


def test_static_files_are_package_data():
    """pyproject's package-data globs cover every file under api/static."""
    from fnmatch import fnmatch

    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    globs = data["tool"]["setuptools"]["package-data"]["framegraph_service"]
    api_dir = REPO / "api"
    for p in STATIC_DIR.rglob("*"):
        if p.is_file():
            rel = Path(p).relative_to(api_dir).as_posix()
            assert any(fnmatch(rel, g) and rel.count("/") == g.count("/") for g in globs), rel
