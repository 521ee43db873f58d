"""The API docs, Swagger UI at /docs and ReDoc at /redoc, with their scripts and styles
served from this installation (the fastapi-offline package's copies under /static/docs):
they load without a CDN, offline, and under the page's Content-Security-Policy."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from importlib.resources import files
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS = Path(str(files("fastapi_offline") / "static"))
PREFIX = "/static/docs"

router = APIRouter(include_in_schema=False)
router.mount(PREFIX, StaticFiles(directory=ASSETS), name="docs-assets")


def _page(
    request: Request, render: Callable[..., HTMLResponse], name: str, **assets: str
) -> HTMLResponse:
    """One docs page: render's HTML for this app's schema, titled after the app, with its
    assets (keyword -> file under PREFIX) served from here, under the request's root path."""
    root = str(request.scope.get("root_path", ""))
    return render(
        openapi_url=f"{root}{request.app.openapi_url}",
        title=f"{request.app.title} - {name}",
        **{k: f"{root}{PREFIX}/{file}" for k, file in assets.items()},
    )


@router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    return _page(
        request,
        get_swagger_ui_html,
        "Swagger UI",
        swagger_js_url="swagger-ui-bundle.js",
        swagger_css_url="swagger-ui.css",
        swagger_favicon_url="favicon.png",
    )


@router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    return _page(
        request,
        partial(get_redoc_html, with_google_fonts=False),
        "ReDoc",
        redoc_js_url="redoc.standalone.js",
        redoc_favicon_url="favicon.png",
    )
