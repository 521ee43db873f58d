"""report.html opens offline: headless Chromium shows it without one network request."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
if not CHROMIUM.exists():
    pytest.skip("the report test needs Debian's Chromium at /usr/bin/chromium",
                allow_module_level=True)  # fmt: skip
sync_api = pytest.importorskip("playwright.sync_api", reason="the playwright package is missing")
CRDESIGN = Path(sys.executable).with_name("crdesign")
ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run"]  # fmt: skip


def test_report_html_is_self_contained(tmp_path):
    out = tmp_path / "run"
    subprocess.run([CRDESIGN, "optimize", "mobile_platform", "--population", "8",
                    "--generations", "2", "--workers", "1", "--quiet", "--out", str(out)],
                   check=True, capture_output=True, timeout=600)  # fmt: skip
    res = json.loads((out / "result.json").read_text())
    page_url = (out / "report.html").resolve().as_uri()
    requests: list[str] = []
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        page = browser.new_page()
        page.on("request", lambda r: requests.append(r.url))
        page.goto(page_url)
        text = page.inner_text("body")
        images = page.eval_on_selector_all("img", "els => els.map(e => e.naturalWidth)")
        browser.close()
    assert requests == [page_url]  # the page itself, nothing else
    assert images and all(w > 0 for w in images)  # both pictures drawn, from data URIs
    assert "Motor sizing" in text and "Sensitivity" in text
    reached = sum(res["best"]["reached"])
    assert f"{reached} of 1758 targets certified" in text
    assert len(res["fingerprint"]) == 16 and res["fingerprint"] in text
