"""The whole service on loopback: redis-server (AOF), Celery workers and uvicorn, as
separate processes started with the same commands as docker-compose.yml."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from support import RedisServer, free_port

TOKENS = {"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}
ALICE = {"Authorization": "Bearer tok-alice-0123456789"}
BOB = {"Authorization": "Bearer tok-bob-0123456789ab"}
CRDESIGN = [sys.executable, "-m", "api.cli"]


class Service:
    """A redis-server, N workers and one API server; each restartable or killable."""

    def __init__(self, workdir: Path, n_workers: int = 2):
        self.dir = workdir
        self.redis = RedisServer(workdir / "redis")
        self.api_port = free_port()
        self.n_workers = n_workers
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        self.api: subprocess.Popen[bytes] | None = None
        self.logs = workdir / "logs"
        self.logs.mkdir()
        (workdir / "redis").mkdir()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.api_port}"

    def env(self) -> dict[str, str]:
        import json

        env = dict(os.environ)
        env.update(
            CRDESIGN_REDIS_URL=self.redis.url,
            CRDESIGN_API_TOKENS=json.dumps(TOKENS),
            CRDESIGN_STALL_SECONDS="4",
            CRDESIGN_WATCHDOG_INTERVAL="1",
            CRDESIGN_SSE_HEARTBEAT="1",
            CRDESIGN_MAX_POPULATION="200",
            PYTHONUNBUFFERED="1",
        )
        return env

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen[bytes]:
        fh = open(self.logs / log, "ab")
        return subprocess.Popen(
            [*CRDESIGN, *args], env=self.env(), stdout=fh, stderr=subprocess.STDOUT,
            cwd=Path(__file__).parents[2], start_new_session=True,
        )  # fmt: skip

    def start_worker(self, name: str) -> None:
        self.workers[name] = self._spawn(
            ["worker", "--concurrency", "1", "--name", f"{name}@%h"], f"{name}.log"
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
