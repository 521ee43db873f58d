"""What the browser tests share: the service's token and settings, Chromium's flags, and the
page steps every test takes (sign in, wait for a job's view, read a canvas). The fixtures
that start the service and the browser are in conftest.py."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

import httpx
import pytest

from api.local import Service

if TYPE_CHECKING:
    from playwright.sync_api import Page

CHROMIUM = Path("/usr/bin/chromium")
try:
    from playwright import sync_api as _sync_api
except ImportError:  # the tests that need it skip (require_browser)
    _sync_api = None

TOKEN = "tok-web-0123456789"
TOKENS = {TOKEN: "web"}
# as tests/system/service_harness.py: a deployment's watchdog and stall settings (a 4 s stall
# limit here re-sent evaluations that had only waited in a loaded machine's queue)
ENV = {
    "CRDESIGN_SSE_HEARTBEAT": "1",
    "CRDESIGN_MAX_POPULATION": "200",
}
ARGS = [
    "--no-sandbox",
    "--headless",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
OUTPUT = Path(__file__).parent / "output"
TIMEOUT_MS = 60_000
if _sync_api is not None:
    # every expect waits as long as a page action: on a loaded machine a worker's first job
    # (its kernels compiling) takes longer than playwright's default of 5 s
    _sync_api.expect.set_options(timeout=TIMEOUT_MS)


def require_browser() -> ModuleType:
    """playwright.sync_api, or the calling test module skipped without Chromium or it."""
    if not CHROMIUM.exists():
        pytest.skip(
            "the web tests need Debian's Chromium at /usr/bin/chromium (apt-get install chromium)",
            allow_module_level=True,
        )
    if _sync_api is None:
        pytest.skip("the playwright package is missing", allow_module_level=True)
    return _sync_api


def csp_violations(pg: Page) -> list[str]:
    """What the page's Content-Security-Policy refused, as Chromium reports it."""
    seen: list[str] = []
    pg.on("console", lambda m: seen.append(m.text) if "Content Security Policy" in m.text else None)
    return seen


def result_of(service: Service, job_id: str) -> dict:
    """GET /v1/jobs/{id}/result, waiting for the answer as long as a page action may take
    (httpx's own default of 5 s gives up while a loaded machine keeps the API waiting)."""
    r = httpx.get(
        f"{service.url}/v1/jobs/{job_id}/result",
        headers={"Authorization": f"Bearer {TOKEN}"},
        timeout=TIMEOUT_MS / 1000,
    )
    assert r.status_code == 200, r.text
    return r.json()


def sign_in(page: Page, key: str = TOKEN) -> None:
    page.fill("#api-key", key)
    page.click("#login-btn")


def signed_in(page: Page) -> None:
    sign_in(page)
    _sync_api.expect(page.locator("#jobs-table")).to_be_visible()
    # the form is pre-filled from the first built-in problem
    _sync_api.expect(page.locator("#joints-table tbody tr")).to_have_count(3)


def fill_job(page: Page, population: int, generations: int, mode: str) -> None:
    page.select_option("#ws-source", "mobile_platform")
    page.fill("#population", str(population))
    page.fill("#generations", str(generations))
    page.select_option("#mode", mode)


def opened_job_id(page: Page) -> str:
    _sync_api.expect(page.locator("#job-view")).to_be_visible()
    _sync_api.expect(page.locator("#job-id")).not_to_be_empty()
    return page.locator("#job-id").inner_text()


def watch_text(page: Page, selector: str) -> None:
    """Record every text #selector shows, in window.__seen (a MutationObserver catches
    updates faster than polling could)."""
    page.evaluate(
        """sel => {
            const el = document.querySelector(sel);
            window.__seen = [el.textContent];
            new MutationObserver(recs => {
                for (const r of recs) {
                    for (const n of r.addedNodes) window.__seen.push(n.textContent);
                    if (r.type === "characterData") window.__seen.push(r.target.data);
                }
            }).observe(el, {childList: true, characterData: true, subtree: true});
        }""",
        selector,
    )


def non_background_pixels(page: Page, selector: str) -> int:
    return page.evaluate(
        """sel => {
            const c = document.querySelector(sel);
            const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
            const bg = [d[0], d[1], d[2]];  // the corner is background
            let n = 0;
            for (let i = 0; i < d.length; i += 4) {
                if (Math.abs(d[i] - bg[0]) + Math.abs(d[i + 1] - bg[1])
                    + Math.abs(d[i + 2] - bg[2]) > 30) n++;
            }
            return n;
        }""",
        selector,
    )
