"""docker compose for real: the shipped stack in containers built from deploy/Dockerfile.

A job over the published port equals the in-process run with 2 and 3 worker containers,
after `--scale worker=3` mid-job and after one worker container is killed mid-job, and the
finished jobs are still there after `down` and `up` (the redis-data volume). Issue 27: the
stack is in production with the stand-in file merged (a placeholder token 401, a process
given one exits), bounded (memory, CPUs, log rotation, Redis maxmemory and a password its
healthcheck needs), and the runbooks work: the workers rolled one at a time while the API
answers and a job keeps its result, a backup restored into a removed stack. Only the base
images are local stand-ins (deploy/standin/): this machine cannot pull from Docker Hub.

Runs in CI (CI set) or with CRDESIGN_COMPOSE_TEST=1; CRDESIGN_COMPOSE_TEST=0 skips it. It
installs Docker from Debian's packages and starts dockerd when needed (as root), and removes
every container, network, volume and image it made except the stand-in base images, which it
reuses by tag (deploy/standin/build-images.sh).
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import httpx
import pytest
from compose_harness import (
    ROOT,
    RUNBOOKS,
    STANDIN_SCRIPT,
    Engine,
    Stack,
    compose_version,
    docker_answers,
    install_packages,
    missing_packages,
    run,
)
from support import free_port

from core.run import LocalEvaluator, Run, run_local
from core.spec import ProblemSpec
from worker.jobs import job_settings

pytestmark = [pytest.mark.slow, pytest.mark.timeout(2400)]

# mobile_platform in fast mode: long enough (about 20 s with 2 worker containers on 2 idle
# cores) that a third worker container joins mid-job and a kill lands mid-job; every job
# here runs this spec, so one in-process run is the reference.
BODY = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "algorithm": "eda", "population": 24, "generations": 30, "seed": 11, "mode": "fast",
}  # fmt: skip
TOTAL = BODY["population"] * BODY["generations"]
RECOVERY_BOUND = 30.0  # s from a worker's death to its job's end (docs/DEPLOY.md)


def wanted() -> bool:
    flag = os.environ.get("CRDESIGN_COMPOSE_TEST")
    return flag == "1" if flag is not None else bool(os.environ.get("CI"))


def unavailable(reason: str) -> None:
    """Fail where the test must run (CI), skip elsewhere."""
    if os.environ.get("CI"):
        pytest.fail(reason)
    pytest.skip(reason)


@dataclass
class Figures:
    """Measured times, printed at the end of the module (seconds)."""

    lines: list[str] = field(default_factory=list)

    def add(self, what: str, seconds: float) -> None:
        self.lines.append(f"compose: {what}: {seconds:.1f} s")


@pytest.fixture(scope="module")
def figures(request) -> Iterator[Figures]:
    figs = Figures()
    yield figs
    # past pytest's output capture, so that CI's log shows them
    plugins = request.config.pluginmanager
    reporter = plugins.get_plugin("terminalreporter")
    with plugins.get_plugin("capturemanager").global_and_fixture_disabled():
        for line in figs.lines:
            reporter.write_line(line)


@pytest.fixture(scope="module")
def stack(tmp_path_factory, figures) -> Iterator[Stack]:
    if not wanted():
        pytest.skip("the compose test runs in CI or with CRDESIGN_COMPOSE_TEST=1")
    root = os.geteuid() == 0
    missing = missing_packages()
    if missing:
        if not root:
            unavailable(f"needs {', '.join(missing)} (Debian's packages; installing needs root)")
        t0 = time.monotonic()
        install_packages(missing)
        figures.add(f"apt-get install {' '.join(missing)}", time.monotonic() - t0)
    if not root and not docker_answers():
        unavailable("no Docker engine answers, and starting dockerd needs root")
    engine = Engine(tmp_path_factory.mktemp("dockerd"))
    engine.start()
    figures.lines.append(f"compose: {compose_version()}")
    stack = None
    try:
        t0 = time.monotonic()
        base, redis = run([str(STANDIN_SCRIPT)], timeout=1800).split()
        figures.add("stand-in base images (built, or found by tag)", time.monotonic() - t0)
        stack = Stack(base, redis, api_port=free_port(), flower_port=free_port())
        t0 = time.monotonic()
        stack.build()
        figures.add("crdesign image build", time.monotonic() - t0)
        t0 = time.monotonic()
        stack.up(workers=2)
        stack.wait_ready(2)
        figures.add("up --scale worker=2 until /readyz lists 2 workers", time.monotonic() - t0)
        yield stack
    finally:
        if stack is not None:
            stack.remove()
        figures.lines.append(f"compose: {engine.stop()}")


@pytest.fixture(scope="module")
def reference(figures) -> dict:
    """The in-process run of BODY (what `crdesign optimize` computes)."""
    t0 = time.monotonic()
    problem = ProblemSpec.model_validate(BODY["problem"]).to_problem()
    with LocalEvaluator(problem, BODY["mode"], workers=1) as ev:
        state = run_local(Run(problem, job_settings(BODY)), ev).to_state()
    figures.add("the in-process reference run, 1 process", time.monotonic() - t0)
    return state


def submit(stack: Stack) -> str:
    # the API voxelises the workspace before it answers
    r = httpx.post(f"{stack.url}/v1/jobs", json=BODY, headers=stack.headers, timeout=300)
    assert r.status_code == 202, r.text
    return str(r.json()["id"])


def snapshot(stack: Stack, jid: str) -> dict:
    r = httpx.get(f"{stack.url}/v1/jobs/{jid}", headers=stack.headers, timeout=30)
    assert r.status_code == 200, r.text
    return dict(r.json())


def wait(stack: Stack, jid: str, until=lambda job: False, timeout: float = 900) -> dict:
    """Poll until the job has ended or ``until`` holds."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = snapshot(stack, jid)
        if job["state"] in ("succeeded", "failed", "cancelled") or until(job):
            return job
        time.sleep(0.25)
    raise AssertionError(f"job {jid} did not get there in {timeout} s: {job}")


def result(stack: Stack, jid: str) -> dict:
    r = httpx.get(f"{stack.url}/v1/jobs/{jid}/result", headers=stack.headers, timeout=60)
    assert r.status_code == 200, r.text
    return dict(r.json())


def strip(history: list[dict]) -> list[dict]:
    return [{k: v for k, v in h.items() if k != "eval_seconds"} for h in history]


def assert_in_process_result(stack: Stack, jid: str, reference: dict) -> None:
    job = wait(stack, jid)
    assert job["state"] == "succeeded", job
    assert job["evaluations_done"] == TOTAL  # nothing lost, nothing counted twice
    res = result(stack, jid)
    best = min((e for e in reference["evaluations"] if e["feasible"]), key=lambda e: e["objective"])
    assert res["best"]["x"] == best["x"]
    assert res["best"]["objective"] == best["objective"]
    assert strip(res["history"]) == strip(reference["history"])


def timed_job(stack: Stack, reference: dict) -> tuple[str, float]:
    t0 = time.monotonic()
    jid = submit(stack)
    assert_in_process_result(stack, jid, reference)
    return jid, time.monotonic() - t0


def evaluations_logged(log: str) -> int:
    """Evaluation tasks a worker's log shows finished."""
    return len(re.findall(r"Task crdesign\.evaluate\w*\[[^\]]+\] succeeded", log))


FINISHED: list[str] = []  # ids of the jobs this module finished, for the persistence check


# docker-compose.yml's bounds, as `docker inspect` shows them: bytes, billionths of a CPU
LIMITS = {"redis": (2 * 2**30, 10**9), "api": (4 * 2**30, 10**9),
          "worker": (1536 * 2**20, 10**9), "flower": (512 * 2**20, 5 * 10**8)}  # fmt: skip
LOGS = {"Type": "json-file", "Config": {"max-file": "5", "max-size": "10m"}}
PLACEHOLDER = {"Authorization": "Bearer change-me-alice"}  # what the file used to ship


def test_production_by_default_refuses_placeholder_tokens(stack, figures):
    """Finding 1 of issue 27: the documented route (the stand-in file merged) ran in
    development mode and took the placeholder token. Now production is the default, whatever
    files are merged: a placeholder is 401, and a process given one refuses to start."""
    for name in ("api", "worker", "flower"):
        (c,) = stack.containers(name)[:1]
        env = dict(e.split("=", 1) for e in stack.inspect(c)["Config"]["Env"] if "=" in e)
        assert env["CRDESIGN_ENVIRONMENT"] == "production", name
    r = httpx.get(f"{stack.url}/v1/jobs", headers=PLACEHOLDER, timeout=30)
    assert (r.status_code, r.json()) == (401, {"detail": "missing or invalid API token"})
    r = httpx.get(f"{stack.url}/v1/jobs", headers=stack.headers, timeout=30)
    assert r.status_code == 200, r.text
    # the API published on the host's loopback only
    (api,) = stack.containers("api")
    bindings = stack.inspect(api)["HostConfig"]["PortBindings"]["8000/tcp"]
    assert [b["HostIp"] for b in bindings] == ["127.0.0.1"]
    t0 = time.monotonic()
    tokens = json.dumps({"change-me-alice": "alice", "change-me-bob": "bob"})
    # what a worker and Flower load first (`-A worker.celery_app:app`); the API reads the same
    # settings when it imports its app (a whole API start takes 20-25 s on 2 busy cores)
    done = subprocess.run(
        [*stack.argv, "run", "--rm", "--no-deps", "-e", f"CRDESIGN_API_TOKENS={tokens}",
         "--entrypoint", "python", "worker", "-c", "import worker.celery_app"],
        capture_output=True, text=True, timeout=300, env=stack.env, cwd=ROOT,
    )  # fmt: skip
    figures.add("a worker container given placeholder tokens, to its exit", time.monotonic() - t0)
    assert done.returncode != 0
    assert "production needs real API tokens" in done.stdout + done.stderr


def test_bounds_memory_cpus_logs_and_redis(stack):
    """Finding 2: every container has a memory and CPU limit and rotated logs; Redis has
    maxmemory with noeviction and a password, and its healthcheck fails on NOAUTH."""
    for name, (memory, cpus) in LIMITS.items():
        for c in stack.containers(name):
            host = stack.inspect(c)["HostConfig"]
            assert (host["Memory"], host["NanoCpus"]) == (memory, cpus), name
            assert host["LogConfig"] == LOGS, name
    (redis,) = stack.containers("redis")
    cli = ["docker", "exec", redis, "redis-cli"]
    assert run([*cli, "CONFIG", "GET", "maxmemory"], timeout=60).split() == [
        "maxmemory", str(2**30)]  # fmt: skip
    assert run([*cli, "CONFIG", "GET", "maxmemory-policy"], timeout=60).split() == [
        "maxmemory-policy", "noeviction"]  # fmt: skip
    state = stack.inspect(redis)["State"]["Health"]["Status"]
    assert state == "healthy"
    (test,) = stack.inspect(redis)["Config"]["Healthcheck"]["Test"][1:]  # CMD-SHELL, command
    no_auth = ["docker", "exec", redis, "env", "-u", "REDISCLI_AUTH"]
    wrong = ["docker", "exec", "-e", "REDISCLI_AUTH=wrong-password", redis]
    for argv in (no_auth, wrong):
        done = subprocess.run([*argv, "sh", "-c", test], capture_output=True, timeout=60)
        assert done.returncode == 1, (argv, done)
    # the old healthcheck, `redis-cli ping`, passed on NOAUTH (exit 0)
    done = subprocess.run([*no_auth, "redis-cli", "ping"], capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert (done.returncode, done.stdout.split()[0]) == (0, "NOAUTH")
    assert subprocess.run(["docker", "exec", redis, "sh", "-c", test], timeout=60).returncode == 0


def test_job_with_two_workers_equals_the_in_process_run(stack, reference, figures):
    jid, seconds = timed_job(stack, reference)
    FINISHED.append(jid)
    figures.add(f"job {BODY['population']} x {BODY['generations']} with 2 workers", seconds)


def test_flower_answers_on_loopback(stack):
    deadline = time.monotonic() + 120
    while True:
        try:
            r = httpx.get(f"{stack.flower_url}/healthcheck", timeout=5)
            break
        except httpx.HTTPError:
            if time.monotonic() > deadline:
                raise
            time.sleep(1)
    assert (r.status_code, r.text) == (200, "OK")


def test_scale_to_three_workers_mid_job(stack, reference, figures):
    before = set(stack.containers("worker"))
    assert len(before) == 2
    # The third container is created before the job and started mid-job: creating it copies
    # the image's files (tens of seconds with dockerd's vfs storage driver), and a job of 8 s
    # on a quiet machine can end before a container created mid-job has started.
    stack.compose("up", "--no-start", "--no-build", "--no-deps", "--scale", "worker=3", "worker")
    jid = submit(stack)
    wait(stack, jid, until=lambda job: job["generation"] >= 1)
    stack.up(workers=3)
    now = set(stack.containers("worker"))
    assert before < now and len(now) == 3, "scaling up restarted or lost a worker"
    (new,) = now - before
    job = wait(stack, jid)
    assert job["state"] == "succeeded", job
    assert job["generation"] > 1, "the job ended before the third worker could join"
    assert evaluations_logged(stack.logs(new)) > 0, "the new worker took no evaluation"
    assert_in_process_result(stack, jid, reference)
    FINISHED.append(jid)
    stack.wait_ready(3)
    jid, seconds = timed_job(stack, reference)
    FINISHED.append(jid)
    figures.add(f"job {BODY['population']} x {BODY['generations']} with 3 workers", seconds)


def test_worker_container_killed_mid_job(stack, reference, figures):
    workers = stack.containers("worker")
    assert len(workers) == 3
    jid = submit(stack)
    # A quarter into the fifth generation from the end: every worker still holds an evaluation
    # message, and so little work is left that the time from the kill to the job's end is the
    # recovery. (A quarter into the last one, the job could end between two polls, before the
    # kill: a generation takes about 0.25 s with 3 workers on a quiet machine.)
    p, g = BODY["population"], BODY["generations"]
    at = (g - 5) * p + p // 4
    before = wait(stack, jid, until=lambda j: j["evaluations_done"] >= at)
    assert before["state"] == "running", f"the job ended before the kill: {before}"
    victim = workers[0]
    run(["docker", "kill", victim], timeout=60)  # what `docker compose kill` sends, to one
    t_kill = time.monotonic()
    job = wait(stack, jid)
    seconds = time.monotonic() - t_kill
    figures.add(f"SIGKILL of one of 3 worker containers at evaluation {before['evaluations_done']}"
                f" of {TOTAL} to the job's end", seconds)  # fmt: skip
    assert job["state"] == "succeeded", job
    assert seconds < RECOVERY_BOUND
    assert_in_process_result(stack, jid, reference)
    FINISHED.append(jid)
    # `docker kill` counts as stopped by hand: restart: unless-stopped does not bring it back
    figures.lines.append(
        f"compose: killed worker container running afterwards: {stack.running(victim)}"
    )


def test_down_and_up_keep_the_finished_jobs(stack, figures):
    assert FINISHED, "no finished job to look for"
    before = {jid: (snapshot(stack, jid), result(stack, jid)) for jid in FINISHED}
    t0 = time.monotonic()
    stack.compose("down", "-t", "30")  # the containers and network go; the volume stays
    assert stack.containers("redis") == []
    stack.up(workers=2)
    stack.wait_ready(2)
    figures.add("down, then up --scale worker=2 until ready", time.monotonic() - t0)
    after = {jid: (snapshot(stack, jid), result(stack, jid)) for jid in FINISHED}
    assert json.dumps(after, sort_keys=True) == json.dumps(before, sort_keys=True)
    assert all(job["state"] == "succeeded" for job, _ in after.values())


class Poller(threading.Thread):
    """GETs a URL every 0.1 s until stopped; the answers it got that were not 200."""

    def __init__(self, url: str, headers: dict[str, str]):
        super().__init__(daemon=True)
        self.url, self.headers = url, headers
        self.stopped = threading.Event()
        self.count = 0
        self.failures: list[str] = []

    def run(self) -> None:
        with httpx.Client(timeout=5) as client:
            while not self.stopped.is_set():
                try:
                    r = client.get(self.url, headers=self.headers)
                    if r.status_code != 200:
                        self.failures.append(f"{r.status_code} {r.text[:200]}")
                except httpx.HTTPError as exc:
                    self.failures.append(repr(exc))
                self.count += 1
                self.stopped.wait(0.1)


def test_workers_rolled_one_at_a_time_while_the_api_answers(stack, reference, figures):
    """Finding 3's upgrade: deploy/runbooks/roll-workers.sh replaces each worker container
    in turn while a job runs; the API answers every request throughout and the job ends with
    the in-process result."""
    old = set(stack.containers("worker"))
    assert len(old) == 2
    jid = submit(stack)
    wait(stack, jid, until=lambda job: job["generation"] >= 1)
    poller = Poller(f"{stack.url}/v1/jobs/{jid}", stack.headers)
    poller.start()
    t0 = time.monotonic()
    try:
        stack.script(RUNBOOKS / "roll-workers.sh")
        figures.add("roll-workers.sh, 2 worker containers, a job running", time.monotonic() - t0)
    finally:
        poller.stopped.set()
        poller.join(10)
    now = set(stack.containers("worker"))
    assert len(now) == 2 and not now & old, "every old worker container replaced"
    assert poller.count > 20 and poller.failures == [], poller.failures[:5]
    assert_in_process_result(stack, jid, reference)
    FINISHED.append(jid)
    stack.wait_ready(2)


def test_backup_then_restore_into_a_removed_stack(stack, tmp_path, figures):
    """The backup and restore runbooks: a backup of the running stack, `down -v` (every
    container and the volume gone), the restore into a new volume: every finished job and
    its result are back."""
    assert FINISHED, "no finished job to look for"
    before = {jid: (snapshot(stack, jid), result(stack, jid)) for jid in FINISHED}
    backup = tmp_path / "redis.tar"
    t0 = time.monotonic()
    stack.script(RUNBOOKS / "backup.sh", str(backup))
    figures.add(f"backup.sh ({backup.stat().st_size / 2**20:.1f} MiB)", time.monotonic() - t0)
    stack.compose("down", "-v", "-t", "30")
    t0 = time.monotonic()
    stack.script(RUNBOOKS / "restore.sh", str(backup))
    figures.add("restore.sh into the removed stack", time.monotonic() - t0)
    stack.up(workers=2)
    stack.wait_ready(2)
    after = {jid: (snapshot(stack, jid), result(stack, jid)) for jid in FINISHED}
    assert json.dumps(after, sort_keys=True) == json.dumps(before, sort_keys=True)
