"""Logs and metrics of a real service (uvicorn, redis-server, a Celery worker) with
CRDESIGN_LOG_FORMAT=json and a trusted proxy: the access log is JSON with the request id,
owner, job id and the client the proxy named; the worker logs a start and an end line per
job; /metrics has the job's latencies and evaluations after it ran."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from service_harness import ALICE, ENV, TOKENS
from support import running

from api.local import Service

pytestmark = pytest.mark.slow
JOB = {"problem": {"workspace": {"builtin": "mobile_platform"}}, "population": 6,
       "generations": 2, "seed": 1, "mode": "fast"}  # fmt: skip


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator[Service]:
    env = {**ENV, "CRDESIGN_LOG_FORMAT": "json", "CRDESIGN_FORWARDED_ALLOW_IPS": "127.0.0.1"}
    yield from running(Service(tmp_path_factory.mktemp("obs"), 1, tokens=TOKENS, extra_env=env))


def json_lines(svc: Service, log: str) -> list[dict[str, Any]]:
    """The JSON objects of a child's log (every line must be one)."""
    lines = (svc.logs / log).read_text().splitlines()
    # (as root, Celery warns on stderr before logging is set up)
    lines = lines[next(i for i, line in enumerate(lines) if line.startswith("{")) :]
    return [json.loads(line) for line in lines if line.strip()]


def wait_done(svc: Service, jid: str, timeout: float = 240) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = httpx.get(f"{svc.url}/v1/jobs/{jid}", headers=ALICE, timeout=10).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.3)
    raise AssertionError(f"job {jid} did not finish")


def test_json_logs_request_ids_forwarded_clients_and_job_metrics(service):
    r = httpx.post(f"{service.url}/v1/jobs", json=JOB, timeout=60,
                   headers={**ALICE, "X-Request-ID": "submit-1"})  # fmt: skip
    assert r.status_code == 202, r.text
    assert r.headers["x-request-id"] == "submit-1"
    jid = r.json()["id"]
    job = wait_done(service, jid)
    assert job["state"] == "succeeded", job
    headers = {**ALICE, "X-Request-ID": "read-1", "X-Forwarded-For": "203.0.113.7"}
    assert httpx.get(f"{service.url}/v1/jobs/{jid}", headers=headers, timeout=10).status_code == 200
    time.sleep(0.5)  # the access line is written after the response

    api = json_lines(service, "api.log")
    access = [x for x in api if x["logger"] == "uvicorn.access"]
    (read,) = [x for x in access if x.get("request_id") == "read-1"]
    assert read["client"].startswith("203.0.113.7:")  # the proxy's word, not the peer
    assert (read["method"], read["path"], read["status"]) == ("GET", f"/v1/jobs/{jid}", 200)
    assert (read["owner"], read["job_id"], read["level"]) == ("alice", jid, "INFO")
    (sub,) = [x for x in access if x.get("request_id") == "submit-1"]
    assert (sub["method"], sub["path"], sub["status"]) == ("POST", "/v1/jobs", 202)
    assert (sub["owner"], sub["job_id"]) == ("alice", jid)
    assert sub["client"].startswith("127.0.0.1:")  # no X-Forwarded-For: the peer
    assert all({"time", "level", "logger", "message"} <= set(x) for x in api)

    worker = json_lines(service, "w0.log")
    (start,) = [x for x in worker if x["message"] == "job started" and x.get("job_id") == jid]
    (end,) = [x for x in worker if x["message"] == "job ended" and x.get("job_id") == jid]
    assert (start["owner"], start["state"], start["population"]) == ("alice", "running", 6)
    assert start["request_id"] == "submit-1"  # the submission's, sent with the start task
    assert start["queued_seconds"] >= 0
    assert (end["owner"], end["state"], end["evaluations"], end["generations"]) == (
        "alice", "succeeded", 12, 2,
    )  # fmt: skip
    assert end["best_objective"] == pytest.approx(job["best"]["objective"])
    assert 0 < end["seconds"] < 240
    print(f"\njob ended line: {json.dumps(end)}")

    text = httpx.get(f"{service.url}/metrics", timeout=10).text
    lines = set(text.splitlines())
    for sample in [
        'crdesign_jobs{state="succeeded"} 1.0',
        "crdesign_job_queue_seconds_count 1.0",
        'crdesign_job_run_seconds_count{state="succeeded"} 1.0',
        "crdesign_evaluation_duration_seconds_count 12.0",
        "crdesign_evaluations_total 12.0",
        'crdesign_queue_messages{queue="crdesign"} 0.0',
        "crdesign_pending_messages 0.0",
        "crdesign_workers 1.0",
        'crdesign_http_requests_total{method="POST",route="/v1/jobs",status="202"} 1.0',
    ]:
        assert sample in lines, sample
    run_sum = next(x for x in lines if x.startswith('crdesign_job_run_seconds_sum{state="succ'))
    assert float(run_sum.split()[-1]) == pytest.approx(end["seconds"], abs=0.01)
