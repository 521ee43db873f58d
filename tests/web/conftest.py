"""The browser tests' fixtures: a module-scoped api.local.Service (redis-server, uvicorn, 2
Celery workers) serving the page at /, Debian's headless Chromium through playwright (never
a downloaded browser), and a fresh signed-out page per test that fails the test on an
uncaught error or a Content-Security-Policy refusal."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from web_support import ARGS, CHROMIUM, ENV, TIMEOUT_MS, TOKENS, csp_violations, require_browser

from api.local import Service
from core.run import warm_up


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator[Service]:
    # compile (or load) the kernels here first: with an empty numba cache the workers would
    # compile them while the first job's page waits (about a minute on a loaded 2-core machine)
    warm_up()
    svc = Service(tmp_path_factory.mktemp("web-service"), 2, tokens=TOKENS, extra_env=ENV)
    try:
        svc.start()
        yield svc
    finally:
        svc.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with require_browser().sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture()
def page(browser, service) -> Iterator[Any]:
    context = browser.new_context(viewport={"width": 1500, "height": 1000}, accept_downloads=True)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    blocked = csp_violations(pg)
    pg.set_default_timeout(TIMEOUT_MS)
    r = pg.goto(service.url + "/")
    assert r is not None and "script-src 'self';" in r.headers["content-security-policy"]
    yield pg
    context.close()
    assert not errors, f"uncaught errors in the page: {errors}"
    assert not blocked, f"the Content-Security-Policy blocked: {blocked}"
