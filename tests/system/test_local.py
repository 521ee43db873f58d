"""`crdesign local` as a user runs it: supervised children, several tokens, a clean stop."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from api.local import free_port

pytestmark = pytest.mark.slow
CRDESIGN = [str(Path(sys.executable).with_name("crdesign"))]
TOKENS = {"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}


def children(pid: int) -> dict[int, str]:
    """The direct children of a process: pid -> command line."""
    out = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            cmd = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ")
            out[int(child)] = cmd.decode(errors="replace")
    return out


def alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in status  # a zombie has exited, whoever reaps it


def until(what: str, check, timeout: float = 60.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            got = check()
            if got:
                return got
        except (httpx.HTTPError, OSError, KeyError, ValueError):
            pass
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


def one(kids: dict[int, str], needle: str) -> int:
    (pid,) = [p for p, cmd in kids.items() if needle in cmd]
    return pid


def start_local(tmp_path: Path, workers: int, *args: str) -> tuple[subprocess.Popen, str, Path]:
    port = free_port()
    log = tmp_path / "local.log"
    with log.open("w") as fh:
        # as a shell starts a background job: SIGINT ignored from the start
        proc = subprocess.Popen(
            [*CRDESIGN, "local", "--workers", str(workers), "--port", str(port),
             "--dir", str(tmp_path / "stack"), *args],
            stdout=fh, stderr=subprocess.STDOUT,
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
        )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    until("the stack", lambda: "crdesign is up" in log.read_text(), timeout=120)
    return proc, url, log


def stopped(proc: subprocess.Popen, pids: list[int], sig: signal.Signals) -> float:
    t0 = time.time()
    proc.send_signal(sig)
    assert proc.wait(60) == 0
    took = time.time() - t0
    assert [p for p in pids if alive(p)] == []
    return took


def test_local_restarts_what_dies_takes_a_token_file_and_stops_on_sigint(tmp_path):
    token_file = tmp_path / "tokens.json"
    token_file.write_text(json.dumps(TOKENS))
    proc, url, log = start_local(tmp_path, 1, "--tokens", str(token_file))
    try:
        text = log.read_text()
        assert f"the web page is at {url}/ " in text and "owners alice, bob" in text
        page = httpx.get(f"{url}/", timeout=10)
        assert page.status_code == 200 and "text/html" in page.headers["content-type"]
        for token in TOKENS:  # both tokens of the file, read by the services themselves
            r = httpx.get(f"{url}/v1/jobs", headers={"Authorization": f"Bearer {token}"})
            assert (r.status_code, r.json()["count"]) == (200, 0)
        assert httpx.get(f"{url}/v1/jobs", headers={"Authorization": "Bearer x"}).status_code == 401

        kids = children(proc.pid)
        worker, api = one(kids, " worker "), one(kids, " serve ")
        pool = list(children(worker))
        os.killpg(worker, signal.SIGKILL)  # the worker and its pool process
        new_worker = until("a new worker", lambda: [p for p in children(proc.pid)
                                                     if p not in kids and " worker " in
                                                     children(proc.pid)[p]])  # fmt: skip
        os.killpg(api, signal.SIGKILL)
        until("the API restarted", lambda: "api exited with code -9; restarted" in log.read_text())
        assert httpx.get(f"{url}/readyz", timeout=10).status_code == 200
        assert "crdesign local: w0 exited with code -9; restarted" in log.read_text()

        everything = [*children(proc.pid), *new_worker, *pool]
        for p in list(everything):
            everything += list(children(p)) if alive(p) else []
        took = stopped(proc, everything, signal.SIGINT)
        print(f"\ncrdesign local stopped on SIGINT in {took:.1f} s, all children gone")
        assert "crdesign local: SIGINT: stopping" in log.read_text()
        with pytest.raises(httpx.ConnectError):
            httpx.get(f"{url}/healthz", timeout=2)
    finally:
        if proc.poll() is None:
            proc.kill()


def test_local_stops_all_its_children_on_sigterm(tmp_path):
    proc, _, log = start_local(tmp_path, 0, "--tokens", json.dumps(TOKENS))
    try:
        kids = list(children(proc.pid))
        assert len(kids) == 2  # redis-server and the API
        stopped(proc, kids, signal.SIGTERM)
        assert "crdesign local: SIGTERM: stopping" in log.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
