"""The browser side of the service: ``/`` (links), ``/ui`` (live view), ``/docs``, ``/redoc``.

Every asset comes from ``api/static/`` inside the package (``/static/...``), so the pages
work on a network without internet. These pages and assets hold no data and need no
token; the API calls the pages make carry the token the user types (``/ui`` keeps it in
the browser's ``sessionStorage``).
"""

from __future__ import annotations

import base64
import hashlib
import html
import re
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import (
    get_redoc_html,
    get_swagger_ui_html,
    get_swagger_ui_oauth2_redirect_html,
)
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

__all__ = ["install_ui", "ui_open_paths", "STATIC_DIR", "DOCS_URL", "REDOC_URL",
           "OAUTH2_REDIRECT_URL", "UI_URL"]

STATIC_DIR = Path(__file__).resolve().parent / "static"
STATIC_URL = "/static"
UI_URL = "/ui"
DOCS_URL = "/docs"
REDOC_URL = "/redoc"
OAUTH2_REDIRECT_URL = "/docs/oauth2-redirect"
_VENDOR = f"{STATIC_URL}/vendor"

_INLINE_SCRIPT = re.compile(r"<script(?![^>]*\bsrc=)[^>]*>(.*?)</script>", re.S)


def _static_files() -> list[str]:
    return sorted(p.relative_to(STATIC_DIR).as_posix() for p in STATIC_DIR.rglob("*")
                  if p.is_file())


def ui_open_paths() -> set[str]:
    """The paths served without a token: the pages and every packaged static file."""
    return {"/", UI_URL, DOCS_URL, OAUTH2_REDIRECT_URL, REDOC_URL} | {
        f"{STATIC_URL}/{rel}" for rel in _static_files()}


def _csp(page: str, *, inline_styles: bool = False, workers: bool = False) -> str:
    """A Content-Security-Policy letting ``page`` reach only its own origin.

    Its inline scripts (the import map of ``/ui``, Swagger UI's start-up script) are
    allowed by their hashes; nothing else inline runs. The documentation pages need
    inline styles (their libraries inject them) and ReDoc a worker from a blob: URL;
    ReDoc's footer logo from its CDN is refused, so the page calls no outside host.
    """
    hashes = "".join(
        " 'sha256-" + base64.b64encode(hashlib.sha256(m.encode()).digest()).decode() + "'"
        for m in _INLINE_SCRIPT.findall(page) if m.strip())
    style = "'self' 'unsafe-inline'" if inline_styles else "'self'"
    worker = "; worker-src 'self' blob:" if workers else ""
    return (f"default-src 'self'; script-src 'self'{hashes}; style-src {style}; "
            "img-src 'self' data:; font-src 'self' data:; connect-src 'self'; "
            f"object-src 'none'; base-uri 'none'; frame-ancestors 'self'{worker}")


def _with_csp(response: HTMLResponse, **kw) -> HTMLResponse:
    response.headers["Content-Security-Policy"] = _csp(response.body.decode(), **kw)
    return response


def _root_page(root: str) -> str:
    links = [(f"{root}{UI_URL}", "Live view of the frames (tree and 3D)"),
             (f"{root}/graph.svg", "The frame tree as a picture (view_frames)"),
             (f"{root}{DOCS_URL}", "API documentation (Swagger UI)"),
             (f"{root}{REDOC_URL}", "API documentation (ReDoc)"),
             (f"{root}/health", "Health")]
    items = "\n".join(f'    <li><a href="{html.escape(h)}">{html.escape(t)}</a></li>'
                      for h, t in links)
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<title>framegraph</title>\n<link rel=\"icon\" href=\"data:,\">\n</head>\n<body>\n"
            "  <h1>framegraph</h1>\n  <ul>\n" + items + "\n  </ul>\n</body>\n</html>\n")


def install_ui(app: FastAPI) -> None:
    """Add the static files, ``/``, ``/ui``, ``/docs``, ``/docs/oauth2-redirect``, ``/redoc``."""
    app.mount(STATIC_URL, StaticFiles(directory=STATIC_DIR), name="static")
    page = (STATIC_DIR / "ui" / "index.html").read_text()
    csp = _csp(page)

    # plain Starlette routes, as FastAPI's own docs routes are: pages, not API operations
    def page_route(path: str):
        def register(endpoint):
            app.add_route(path, endpoint, methods=["GET"], include_in_schema=False)
            return endpoint
        return register

    @page_route("/")
    async def root(request: Request) -> HTMLResponse:
        return HTMLResponse(_root_page(request.scope.get("root_path", "").rstrip("/")))

    @page_route(UI_URL)
    async def ui(request: Request) -> HTMLResponse:
        return HTMLResponse(page, headers={"Content-Security-Policy": csp,
                                           "Cache-Control": "no-cache"})

    @page_route(DOCS_URL)
    async def swagger(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "").rstrip("/")
        return _with_csp(get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}", title=f"{app.title} - Swagger UI",
            oauth2_redirect_url=f"{root}{OAUTH2_REDIRECT_URL}",
            swagger_js_url=f"{root}{_VENDOR}/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{_VENDOR}/swagger-ui/swagger-ui.css",
            swagger_favicon_url=f"{root}{_VENDOR}/swagger-ui/favicon-32x32.png",
            # no badge from the online validator: the page calls no outside host
            swagger_ui_parameters={"validatorUrl": None}), inline_styles=True)

    @page_route(OAUTH2_REDIRECT_URL)
    async def swagger_redirect(request: Request) -> HTMLResponse:
        return _with_csp(get_swagger_ui_oauth2_redirect_html())

    @page_route(REDOC_URL)
    async def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "").rstrip("/")
        return _with_csp(get_redoc_html(
            openapi_url=f"{root}{app.openapi_url}", title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{_VENDOR}/redoc/redoc.standalone.js",
            redoc_favicon_url=f"{root}{_VENDOR}/swagger-ui/favicon-32x32.png",
            with_google_fonts=False), inline_styles=True, workers=True)
