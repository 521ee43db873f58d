"""Outages and readiness (issue 27, finding 4), against a real uvicorn and redis-server: the
API is ready with Redis alone, and with Redis paused, unresolvable or behind a resolver that
never answers, /readyz, /metrics and /v1/jobs answer 503 within CRDESIGN_REDIS_TIMEOUT."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from service_harness import ALICE, ENV, TOKENS
from support import running

from api.local import Service, free_port

pytestmark = pytest.mark.slow
TIMEOUT = 1.0  # CRDESIGN_REDIS_TIMEOUT, the default
SLACK = 0.5  # s an answer may take beyond it
ROOT = Path(__file__).resolve().parents[2]
PROBES = {
    "/readyz": {},
    "/readyz/workers": {},
    "/metrics": {},
    "/v1/jobs": ALICE,
}


@pytest.fixture(scope="module")
def api_only(tmp_path_factory) -> Iterator[Service]:
    yield from running(Service(tmp_path_factory.mktemp("outage"), 0, tokens=TOKENS, extra_env=ENV))


def timed(url: str) -> dict[str, tuple[int, float, dict | str]]:
    """path -> (status, seconds, body) of each probe, one after the other."""
    out = {}
    with httpx.Client(timeout=60) as c:
        for path, headers in PROBES.items():
            t = time.perf_counter()
            r = c.get(f"{url}{path}", headers=headers)
            took = time.perf_counter() - t
            body = r.json() if r.headers["content-type"].startswith("application/json") else ""
            out[path] = (r.status_code, took, body)
    return out


def report(what: str, answers: dict[str, tuple[int, float, dict | str]]) -> None:
    print(f"\n{what}: " + ", ".join(f"{p} {s} in {t:.2f} s" for p, (s, t, _) in answers.items()))


def assert_down(answers: dict[str, tuple[int, float, dict | str]]) -> None:
    down = {"redis": False, "workers": 0}
    assert answers["/readyz"][0::2] == (503, down)
    assert answers["/readyz/workers"][0::2] == (503, down)
    unavailable = {"detail": "the job store (Redis) is unavailable; nothing was written. "
                   "Retry in a moment"}  # fmt: skip
    assert answers["/metrics"][0::2] == (503, unavailable)
    assert answers["/v1/jobs"][0::2] == (503, unavailable)
    for path, (_, took, _) in answers.items():
        assert took < TIMEOUT + SLACK, (path, took)


def test_ready_without_workers_and_503_within_the_deadline_with_redis_paused(api_only):
    up = timed(api_only.url)
    report("Redis up, no worker", up)
    assert up["/readyz"][0::2] == (200, {"redis": True, "workers": 0})
    assert up["/readyz/workers"][0::2] == (503, {"redis": True, "workers": 0})
    assert up["/metrics"][0] == 200 and up["/v1/jobs"][0::2] == (200, {"data": [], "count": 0})
    assert api_only.redis.proc is not None
    os.kill(api_only.redis.proc.pid, signal.SIGSTOP)
    try:
        paused = [timed(api_only.url) for _ in range(3)]
    finally:
        os.kill(api_only.redis.proc.pid, signal.SIGCONT)
    for answers in paused:
        report("Redis paused (SIGSTOP)", answers)
        assert_down(answers)
    # and ready again once Redis answers
    deadline = time.monotonic() + 10
    while timed(api_only.url)["/readyz"][0] != 200:
        assert time.monotonic() < deadline, "not ready again after SIGCONT"
        time.sleep(0.2)


def start_api(workdir: Path, redis_url: str, wrap: list[str] | None = None) -> tuple[
    subprocess.Popen[bytes], str
]:  # fmt: skip
    """`crdesign serve` on a free loopback port with Redis at redis_url (argv prefixed by
    wrap, e.g. to run it in a namespace of its own); (process, base URL)."""
    port = free_port()
    env = {**os.environ, **ENV, "CRDESIGN_REDIS_URL": redis_url,
           "CRDESIGN_API_TOKENS": json.dumps(TOKENS)}  # fmt: skip
    argv = [sys.executable, "-m", "api.cli", "serve", "--port", str(port)]
    with open(workdir / "api.log", "ab") as log:
        proc = subprocess.Popen([*(wrap or []), *argv], env=env, cwd=ROOT, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120
    while True:
        try:
            if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline or proc.poll() is not None:
            os.killpg(proc.pid, signal.SIGKILL)
            raise RuntimeError((workdir / "api.log").read_text())
        time.sleep(0.1)


def stop(proc: subprocess.Popen[bytes]) -> None:
    os.killpg(proc.pid, signal.SIGTERM)
    proc.wait(20)


def assert_down_twice(url: str, what: str) -> None:
    """Every probe answers as assert_down says, in each of two rounds one after the other
    (each reported under what)."""
    for _ in range(2):
        answers = timed(url)
        report(what, answers)
        assert_down(answers)


def test_503_within_the_deadline_when_the_host_is_unresolvable(tmp_path):
    proc, url = start_api(tmp_path, "redis://redis.invalid:6379/0")
    try:
        assert_down_twice(url, "Redis host unresolvable (NXDOMAIN)")
    finally:
        stop(proc)


def _can_unshare() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    return subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _can_unshare(), reason="needs root and unshare (a private resolv.conf)")
def test_503_within_the_deadline_when_the_resolver_never_answers(tmp_path):
    """The API in a mount namespace of its own whose resolv.conf names a nameserver that
    takes queries and never answers (a cluster DNS that is down): getaddrinfo would wait
    2 x 5 s; every answer still comes within the deadline."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.153", 53))  # receives the queries, answers none
    conf = tmp_path / "resolv.conf"
    conf.write_text("nameserver 127.0.0.153\noptions timeout:5 attempts:2\n")
    wrap = ["unshare", "-m", "sh", "-c",
            f'mount --bind "{conf}" /etc/resolv.conf && exec "$0" "$@"']  # fmt: skip
    proc, url = start_api(tmp_path, "redis://redis.crdesign-test:6379/0", wrap)
    try:
        assert_down_twice(url, "resolver never answers")
    finally:
        stop(proc)
        sink.close()
