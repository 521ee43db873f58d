"""The browser client: the single page at /, its static files under /static and the
built-in problem specs it pre-fills its form from (GET /v1/builtins, no token: the specs
hold no secrets)."""

from __future__ import annotations

from functools import cache
from pathlib import Path
from typing import Any

from fastapi import APIRouter
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from core.problem import builtins as problems
from core.spec import ProblemSpec

STATIC = Path(__file__).parents[1] / "static"

router = APIRouter()
router.mount("/static", StaticFiles(directory=STATIC), name="static")


@router.get("/", include_in_schema=False)
def index() -> FileResponse:
    """The web client."""
    return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})


@router.get("/v1/builtins", tags=["web"])
def builtins() -> dict[str, dict[str, Any]]:
    """The full ProblemSpec of every built-in problem, by name (no token needed)."""
    return _builtin_specs()


@cache
def _builtin_specs() -> dict[str, dict[str, Any]]:
    return {
        name: ProblemSpec.builtin(name).model_dump(mode="json", exclude_none=True)
        for name in problems.NAMES
    }
