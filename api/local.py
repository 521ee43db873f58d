"""The whole service on this machine without Docker: redis-server (AOF), Celery workers
and uvicorn as child processes, started with the same commands as docker-compose.yml.

Used by ``crdesign local`` (a development stack that restarts what dies, as compose's
``restart: unless-stopped`` does), the service benchmark and the system tests, which kill
and restart its parts.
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
MAXMEMORY = "1gb"  # as docker-compose.yml's redis


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RedisServer:
    """redis-server in a temp dir (AOF optional); restartable on the same port and data.
    maxmemory: its memory limit (a redis-server size such as "20mb"; None: no limit), with
    noeviction: a full Redis refuses writes (503) instead of dropping jobs or messages."""

    def __init__(self, workdir: Path, appendonly: bool = True, maxmemory: str | None = MAXMEMORY):
        self.dir = workdir
        self.port = free_port()
        self.appendonly = appendonly
        self.maxmemory = maxmemory
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def command(self) -> list[str]:
        """redis-server's argv: docker-compose.yml's persistence options (tests check them
        against the compose file) on a private loopback port and directory."""
        exe = shutil.which("redis-server") or "/usr/bin/redis-server"
        return [
            exe,
            "--port",
            str(self.port),
            "--bind",
            "127.0.0.1",
            "--dir",
            str(self.dir),
            "--save",
            "",
            "--appendonly",
            "yes" if self.appendonly else "no",
            "--maxmemory-policy",
            "noeviction",
            *(["--maxmemory", self.maxmemory] if self.maxmemory else []),
        ]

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
            self.proc.wait(30)
            self.proc = None

    def restart(self) -> None:
        self.stop()
        self.start()


DEFAULT_TOKENS = {"change-me-local": "local"}


def read_tokens(tokens: str | None, token: str | None) -> tuple[dict[str, str], Path | None]:
    """The token -> owner map of `crdesign local --tokens/--token` and, when it came from a
    file, that file (the services then read it themselves)."""
    if tokens and token:
        raise ValueError("give --tokens or --token, not both")
    if token:
        return {token: "local"}, None
    if not tokens:
        return dict(DEFAULT_TOKENS), None
    path = None if tokens.lstrip().startswith("{") else Path(tokens)
    try:
        mapping = json.loads(tokens if path is None else path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"--tokens: {exc}") from exc
    if not (
        isinstance(mapping, dict) and mapping and all(isinstance(v, str) for v in mapping.values())
    ):
        raise ValueError('--tokens must be a JSON object of tokens to owners, {"tok": "alice"}')
    return mapping, path


class Service:
    """A redis-server, N workers and one API server; each restartable or killable.

    Tokens are a token -> owner map, or tokens_file a JSON file of one that the services
    read themselves (CRDESIGN_API_TOKENS_FILE), as in a deployment.
    """

    def __init__(
        self,
        workdir: Path,
        n_workers: int = 2,
        tokens: dict[str, str] | None = None,
        extra_env: dict[str, str] | None = None,
        tokens_file: Path | None = None,
        maxmemory: str | None = MAXMEMORY,
    ):
        self.dir = workdir
        self.tokens = tokens or dict(DEFAULT_TOKENS)
        self.tokens_file = tokens_file
        self.pool = "prefork"
        self.extra_env = extra_env or {}
        self.redis = RedisServer(workdir / "redis", maxmemory=maxmemory)
        self.api_port = free_port()
        self.n_workers = n_workers
        self.workers: dict[str, subprocess.Popen[bytes]] = {}
        self.api: subprocess.Popen[bytes] | None = None
        self.logs = workdir / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        (workdir / "redis").mkdir(parents=True, exist_ok=True)
        self._down: dict[str, float] = {}  # child -> when it was seen exited
        self._runs: dict[str, tuple[int, float]] = {}  # child -> (restarts in a row, since)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.api_port}"

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env.update(CRDESIGN_REDIS_URL=self.redis.url, PYTHONUNBUFFERED="1")
        env.pop("CRDESIGN_API_TOKENS_FILE", None)
        if self.tokens_file is not None:
            env["CRDESIGN_API_TOKENS_FILE"] = str(self.tokens_file.resolve())
            env.pop("CRDESIGN_API_TOKENS", None)
        else:
            env["CRDESIGN_API_TOKENS"] = json.dumps(self.tokens)
        env.update(self.extra_env)
        return env

    def _spawn(self, args: list[str], log: str) -> subprocess.Popen[bytes]:
        # its own session: a Ctrl-C in the terminal reaches this process only, which then
        # stops the children in order
        with open(self.logs / log, "ab") as fh:
            return subprocess.Popen(
                [*CRDESIGN, *args],
                env=self.env(),
                stdout=fh,
                stderr=subprocess.STDOUT,
                cwd=Path(__file__).parents[1],
                start_new_session=True,
            )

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
        deadline = time.time() + 120  # a loaded machine takes tens of seconds to import
        while time.time() < deadline:
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                time.sleep(0.1)
        raise RuntimeError("the API did not come up:\n" + (self.logs / "api.log").read_text())

    def stop_api(self) -> None:
        """SIGTERM to the API process alone, as `docker stop` sends it to a container's
        first process: it finishes its requests, their workspace builds too (a SIGTERM to
        its whole group would kill a build under a request), and stops its builders; then
        SIGKILL to whatever of its group is left."""
        if self.api is not None:
            self.api.send_signal(signal.SIGTERM)
            try:
                self.api.wait(20)
            finally:
                try:
                    os.killpg(self.api.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.api.wait(10)
                self.api = None

    def wait_ready(self, workers: int, timeout: float = 60) -> None:
        deadline = time.time() + timeout
        while time.time() < deadline:
            r = httpx.get(f"{self.url}/readyz", timeout=5)
            if r.json()["redis"] and r.json()["workers"] >= workers:
                return
            time.sleep(0.2)
        raise RuntimeError(f"workers not ready: {r.text}")

    def start(self) -> None:
        self.redis.start()
        self.start_api()
        for i in range(self.n_workers):
            self.start_worker(f"w{i}")
        self.wait_ready(self.n_workers)

    def supervise(self) -> list[str]:
        """Restart the children that exited, as compose's `restart: unless-stopped` does:
        0.1 s after the exit, doubling with each restart in a row up to a minute, the count
        starting again once a child ran for 10 s. Returns what it restarted."""
        did = []
        now = time.monotonic()
        children = {"redis": self.redis.proc, "api": self.api, **self.workers}
        for name, proc in children.items():
            if proc is None or proc.poll() is None:
                continue
            down = self._down.setdefault(name, now)
            n, since = self._runs.get(name, (0, now))
            if now - since >= 10.0:
                n = 0
            if now - down < min(60.0, 0.1 * 2**n):
                continue
            if name == "redis":
                self.redis.start()
            elif name == "api":
                self.start_api()
            else:
                self.start_worker(name)
            del self._down[name]
            self._runs[name] = (n + 1, time.monotonic())
            did.append(f"{name} exited with code {proc.returncode}; restarted")
        return did

    def stop(self, grace: float = 0.0) -> None:
        """Stop every child: the workers and the API first (with grace > 0 they get SIGTERM
        and up to grace seconds: a worker finishes its message), then SIGKILL to what is
        left of their process groups; Redis last, saving its data."""
        procs = [*self.workers.values(), *([self.api] if self.api else [])]
        if grace > 0:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + grace
            for p in procs:
                try:
                    p.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(10)
        self.workers.clear()
        self.api = None
        self.redis.stop()
