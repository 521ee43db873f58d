"""The compose stack in real containers on this machine's Docker engine, for test_compose.

Installs Docker from Debian's packages when it is missing, starts dockerd when none answers,
builds the stand-in base images (deploy/standin/, kept between runs by tag) and the crdesign
image, and runs docker compose under a project name of its own, so that the containers,
network, volume and image it made can all be removed afterwards.
"""

from __future__ import annotations

import functools
import json
import os
import secrets
import shutil
import subprocess
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]
OVERRIDE = ROOT / "deploy" / "standin" / "docker-compose.standin.yml"
RUNBOOKS = ROOT / "deploy" / "runbooks"
STANDIN_SCRIPT = ROOT / "deploy" / "standin" / "build-images.sh"
# command -> the Debian package that brings it
PACKAGES = {"dockerd": "docker.io", "docker": "docker.io", "debootstrap": "debootstrap"}


def run(args: Sequence[str], timeout: float, env: dict[str, str] | None = None, **kw) -> str:
    """Run a command; its output, or an error that shows what it printed."""
    done = subprocess.run(
        list(args), capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT, **kw
    )
    if done.returncode != 0:
        out = done.stdout[-3000:] + done.stderr[-3000:]
        raise RuntimeError(f"{' '.join(args)} exited {done.returncode}:\n{out}")
    return done.stdout


def docker_answers() -> bool:
    if shutil.which("docker") is None:
        return False
    try:
        return subprocess.run(["docker", "info"], capture_output=True, timeout=30).returncode == 0
    except subprocess.TimeoutExpired:
        return False


@functools.cache
def compose_command() -> list[str]:
    """The compose command: COMPOSE when set (as for the runbooks: `docker compose`,
    `docker-compose`, or a path to either version's binary), else `docker compose` (v2) where
    the plugin is there, else Debian's docker-compose (1.29). A command that exits 0 on an
    unknown option is refused: every failure of compose would pass for success."""
    chosen = os.environ.get("COMPOSE", "").split()
    if chosen:
        cmd = chosen
    elif subprocess.run(["docker", "compose", "version"], capture_output=True,
                        timeout=30).returncode == 0:  # fmt: skip
        cmd = ["docker", "compose"]
    elif shutil.which("docker-compose"):
        cmd = ["docker-compose"]
    else:
        raise RuntimeError("neither `docker compose` nor docker-compose is installed")
    probe = subprocess.run([*cmd, "--no-such-option"], capture_output=True, timeout=30)
    if probe.returncode == 0:
        raise RuntimeError(f"{' '.join(cmd)} exits 0 on an unknown option: it hides failures")
    return cmd


def compose_version() -> str:
    """What the compose command says its version is, for the test's report."""
    out = run([*compose_command(), "version"], timeout=30).strip().splitlines()
    return out[0] if out else "no version"


def missing_packages() -> list[str]:
    wanted = {pkg for cmd, pkg in PACKAGES.items() if shutil.which(cmd) is None}
    if not os.environ.get("COMPOSE", "").split() and shutil.which("docker-compose") is None:
        try:
            compose_command()
        except (RuntimeError, FileNotFoundError):
            wanted.add("docker-compose")
    return sorted(wanted)


def install_packages(packages: list[str]) -> None:
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    run(["apt-get", "update", "-qq"], timeout=600, env=env)
    run(["apt-get", "install", "-y", "-qq", *packages], timeout=900, env=env)


class Engine:
    """The Docker engine: the one that answers, or a dockerd started here (and stopped by
    stop() when no other containers run on it)."""

    def __init__(self, logdir: Path):
        self.log = logdir / "dockerd.log"
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        if docker_answers():
            return
        # No iptables rules: containers reach one another on compose's network and the host's
        # loopback through the published ports, and nothing beyond this machine. The storage
        # driver is dockerd's own choice (overlay2 where the kernel has it, else vfs).
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen(
                ["dockerd", "--iptables=false"], stdout=log, stderr=subprocess.STDOUT,
                start_new_session=True,
            )  # fmt: skip
        deadline = time.monotonic() + 60
        while not docker_answers():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("dockerd did not start:\n" + self.log.read_text()[-3000:])
            time.sleep(0.5)

    def stop(self) -> str:
        """Stop the dockerd started here; what was done, for the test's report."""
        if self.proc is None:
            return "left the running Docker engine as it was"
        if run(["docker", "ps", "-q"], timeout=60).strip():
            return "left dockerd running: other containers use it"
        self.proc.terminate()
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        return "stopped the dockerd it had started"


class Stack:
    """docker-compose.yml with the stand-in override under a private project name, in
    production with a token and a Redis password of its own, the API on a free loopback
    port."""

    def __init__(self, base_image: str, redis_image: str, api_port: int, flower_port: int):
        self.project = f"crdesign-test-{uuid.uuid4().hex[:8]}"
        self.image = f"crdesign-compose-test:{self.project.rsplit('-', 1)[1]}"
        self.url = f"http://127.0.0.1:{api_port}"
        self.flower_url = f"http://127.0.0.1:{flower_port}"
        self.token = secrets.token_hex(16)
        self.headers = {"Authorization": f"Bearer {self.token}"}
        self.redis_password = secrets.token_hex(16)
        # only the settings given here reach compose's ${...}: none from the caller's shell.
        # CRDESIGN_ENVIRONMENT is not among them: the shipped default (production) applies.
        env = {k: v for k, v in os.environ.items() if not k.startswith("CRDESIGN_")}
        env.update(
            CRDESIGN_BASE_IMAGE=base_image,
            CRDESIGN_REDIS_IMAGE=redis_image,
            CRDESIGN_IMAGE=self.image,
            CRDESIGN_BIND="127.0.0.1",
            CRDESIGN_API_PORT=str(api_port),
            CRDESIGN_FLOWER_PORT=str(flower_port),
            CRDESIGN_API_TOKENS=json.dumps({self.token: "alice"}),
            CRDESIGN_REDIS_PASSWORD=self.redis_password,
            # Compose 1.29 gives up on an engine request after 60 s; creating 4 containers at
            # once with dockerd's vfs storage driver (each a copy of the image) takes longer.
            COMPOSE_HTTP_TIMEOUT="600",
        )
        self.env = env
        self.files = ["-f", "docker-compose.yml", "-f", str(OVERRIDE.relative_to(ROOT))]
        self.argv = [*compose_command(), "-p", self.project, *self.files]

    def compose(self, *args: str, timeout: float = 600) -> str:
        return run([*self.argv, *args], timeout=timeout, env=self.env)

    def build(self) -> None:
        # the three Python services share one image: building the API's builds it
        self.compose("build", "api", timeout=1800)

    def up(self, workers: int) -> None:
        self.compose("up", "-d", "--no-build", "--scale", f"worker={workers}")

    def containers(self, service: str) -> list[str]:
        """Ids of the service's containers, running or not (Compose 2's `ps` lists the
        running ones only, without -a)."""
        return self.compose("ps", "-a", "-q", service).split()

    def inspect(self, container: str) -> dict:
        return dict(json.loads(run(["docker", "inspect", container], timeout=60))[0])

    def script(self, path: Path, *args: str, timeout: float = 900) -> str:
        """A runbook script on this stack: its arguments, then compose's -p and -f."""
        env = {**self.env, "COMPOSE": " ".join(compose_command())}
        return run([str(path), *args, "-p", self.project, *self.files], timeout=timeout, env=env)

    def running(self, container: str) -> bool:
        state = run(["docker", "inspect", "-f", "{{.State.Running}}", container], timeout=60)
        return state.strip() == "true"

    def logs(self, container: str) -> str:
        done = subprocess.run(["docker", "logs", container], capture_output=True, text=True,
                              timeout=60)  # fmt: skip
        return done.stdout + done.stderr

    def wait_ready(self, workers: int, timeout: float = 300) -> int:
        """Wait until /readyz answers 200 with at least this many live workers; their count."""
        deadline = time.monotonic() + timeout
        last = "no answer"
        while time.monotonic() < deadline:
            try:
                r = httpx.get(f"{self.url}/readyz", timeout=5)
                last = f"{r.status_code} {r.text}"
                if r.status_code == 200 and r.json()["workers"] >= workers:
                    return int(r.json()["workers"])
            except httpx.HTTPError as exc:
                last = repr(exc)
            time.sleep(0.5)
        raise AssertionError(f"not ready with {workers} workers in {timeout} s: {last}")

    def remove(self) -> None:
        """Containers, network and volume of the project, then its image."""
        try:
            self.compose("down", "-v", "--remove-orphans", "-t", "10", timeout=900)
        finally:
            subprocess.run(["docker", "rmi", "-f", self.image], capture_output=True, timeout=600)
