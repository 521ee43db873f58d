"""The whole service on this machine without Docker: redis-server (AOF), Celery workers
and uvicorn as child processes, started with the same commands as docker-compose.yml.

Used by ``crdesign local`` (a development stack), the service benchmark and the system
tests, which kill and restart its parts.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import redis

CRDESIGN = [sys.executable, "-m", "api.cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RedisServer:
    """redis-server in a temp dir (AOF optional); restartable on the same port and data."""

    def __init__(self, workdir: Path, appendonly: bool = True):
        self.dir = workdir
        self.port = free_port()
        self.appendonly = appendonly
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def command(self) -> list[str]:
        """redis-server's argv: docker-compose.yml's persistence options (tests check them
        against the compose file) on a private loopback port and directory."""
        exe = shutil.which("redis-server") or "/usr/bin/redis-server"
        return [exe, "--port", str(self.port), "--bind", "127.0.0.1", "--dir", str(self.dir),
                "--save", "", "--appendonly", "yes" if self.appendonly else "no",
                "--maxmemory-policy", "noeviction"]  # fmt: skip

    def start(self) -> None:
        self.proc = subprocess.Popen(
            self.command(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
        )
        client = redis.Redis(port=self.port)
        deadline = time.time() + 10
        while True:
            try:
                client.ping()
                return
            except redis.ConnectionError:
                if time.time() > deadline:
                    raise
                time.sleep(0.05)

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.terminate()
            self.proc.wait(10)
            self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()


class Service:
    """A redis-server, N workers and one API server; each restartable or killable."""

    def __init__(
        self,
        workdir: Path,
        n_workers: int = 2,
        tokens: dict[str, str] | None = None,
        extra_env: dict[str, str] | None = None,
    ):
        self.dir = workdir
        self.tokens = tokens or {"change-me-local": "local"}
        self.pool = "prefork"
        self.extra_env = extra_env or {}
        self.redis = RedisServer(workdir / "redis")
        self.api_port = free_port()
        self.n_workers = n_workers
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        self.api: subprocess.Popen[bytes] | None = None
        self.logs = workdir / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        (workdir / "redis").mkdir(parents=True, exist_ok=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.api_port}"

    def env(self) -> dict[str, str]:

        env = dict(os.environ)
        env.update(
            CRDESIGN_REDIS_URL=self.redis.url,
            CRDESIGN_API_TOKENS=json.dumps(self.tokens),
            PYTHONUNBUFFERED="1",
        )
        env.update(self.extra_env)
        return env

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen[bytes]:
        fh = open(self.logs / log, "ab")
        return subprocess.Popen(
            [*CRDESIGN, *args], env=self.env(), stdout=fh, stderr=subprocess.STDOUT,
            cwd=Path(__file__).parents[2], start_new_session=True,
        )  # fmt: skip

    def start_worker(self, name: str) -> None:
        pool = ["--pool", self.pool] if self.pool != "prefork" else []
        self.workers[name] = self._spawn(
            ["worker", "--concurrency", "1", "--name", f"{name}@%h", *pool], f"{name}.log"
        )

    def kill_worker(self, name: str) -> None:
        """SIGKILL the worker and its pool process (its whole process group)."""
        proc = self.workers.pop(name)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)

    def start_api(self) -> None:
        self.api = self._spawn(
            ["serve", "--host", "127.0.0.1", "--port", str(self.api_port)], "api.log"
        )
        deadline = time.time() + 30
        while time.time() < deadline:
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("the API did not come up:\n" + (self.logs / "api.log").read_text())

    def stop_api(self) -> None:
        if self.api is not None:
            os.killpg(self.api.pid, signal.SIGTERM)
            self.api.wait(20)
            self.api = None

    def wait_ready(self, workers: int, timeout: float = 60) -> None:
        deadline = time.time() + timeout
        while time.time() < deadline:
            r = httpx.get(f"{self.url}/readyz", timeout=5)
            if r.status_code == 200 and len(r.json()["workers"]) >= workers:
                return
            time.sleep(0.2)
        raise RuntimeError(f"workers not ready: {r.text}")

    def start(self) -> None:
        self.redis.start()
        self.start_api()
        for i in range(self.n_workers):
            self.start_worker(f"w{i}")
        self.wait_ready(self.n_workers)

    def stop(self) -> None:
        for name in list(self.workers):
            self.kill_worker(name)
        self.stop_api()
        self.redis.stop()
