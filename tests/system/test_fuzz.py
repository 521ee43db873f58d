"""Property-based fuzzing of the whole OpenAPI schema against the running service
(schemathesis over loopback: uvicorn, redis-server, two Celery workers). Every operation
gets a bounded number of generated requests, valid ones and ones that break the schema,
with a valid token; no response may be a 5xx
or disagree with the schema (status code, content type, headers, body), and afterwards
every worker is alive, /healthz is fast and a valid job succeeds."""

from __future__ import annotations

import itertools
import statistics
import time
from collections import Counter
from collections.abc import Iterator

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from service_harness import ALICE, TOKENS, healthz_times
from support import running

from api.local import Service

pytestmark = pytest.mark.slow

EXAMPLES = 15  # generated requests per operation and mode (13 operations, valid and not)
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_headers_conformance, response_schema_conformance]  # fmt: skip
# small runs: a generated job that is valid must not keep the workers busy for long
ENV = {"CRDESIGN_MAX_POPULATION": "20", "CRDESIGN_MAX_GENERATIONS": "5",
       "CRDESIGN_MAX_JOBS_PER_OWNER": "5", "CRDESIGN_SSE_HEARTBEAT": "1"}  # fmt: skip


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator[Service]:
    yield from running(Service(tmp_path_factory.mktemp("fuzz"), 2, tokens=TOKENS, extra_env=ENV))


def test_the_whole_schema_fuzzed(service):
    schema = schemathesis.openapi.from_url(f"{service.url}/openapi.json")
    statuses: Counter[str] = Counter()
    before = healthz_times(service.url, 20, timeout=10, pause=0.05)
    unbreakable: list[str] = []
    t0 = time.monotonic()
    operations = [result.ok() for result in schema.get_all_operations()]
    for operation, mode in itertools.product(operations, GenerationMode):

        @settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=True,
                  phases=[Phase.explicit, Phase.generate],
                  suppress_health_check=list(HealthCheck))  # fmt: skip
        @given(case=operation.as_strategy(generation_mode=mode))
        def fuzz(case):
            response = case.call(headers=ALICE, timeout=60)
            statuses[f"{case.operation.label} {response.status_code}"] += 1
            case.validate_response(response, checks=CHECKS)

        try:
            fuzz()
        except Unsatisfiable:  # an operation without parameters has nothing to break
            assert mode is GenerationMode.NEGATIVE
            unbreakable.append(operation.label)

    took = time.monotonic() - t0
    total = sum(statuses.values())
    print(f"\nschemathesis: {total} requests over {len({k.rsplit(' ', 1)[0] for k in statuses})} "
          f"operations in {took:.1f} s (no invalid request for {unbreakable}); by status: "
          f"{dict(sorted(statuses.items()))}")  # fmt: skip
    assert not [k for k in statuses if k.rsplit(" ", 1)[1].startswith("5")]

    # afterwards: every worker alive, /healthz fast, a valid job runs
    assert all(p.poll() is None for p in service.workers.values())
    assert service.api is not None and service.api.poll() is None
    after = healthz_times(service.url, 20, timeout=10, pause=0.05)
    print(f"/healthz before: median {statistics.median(before) * 1e3:.1f} ms, after: median "
          f"{statistics.median(after) * 1e3:.1f} ms, max {max(after) * 1e3:.1f} ms")  # fmt: skip
    assert statistics.median(after) < 5 * statistics.median(before)  # a ratio, not a time
    jobs = httpx.get(f"{service.url}/v1/jobs", headers=ALICE, timeout=10).json()["data"]
    for job in jobs:  # what the fuzzing queued makes way
        if job["state"] in ("queued", "running"):
            httpx.post(f"{service.url}/v1/jobs/{job['id']}/cancel", headers=ALICE, timeout=10)
    assert httpx.get(f"{service.url}/readyz", timeout=10).json() == {"redis": True, "workers": 2}
    body = {"problem": {"workspace": {"builtin": "mobile_platform"}}, "population": 4,
            "generations": 1, "seed": 3}  # fmt: skip
    r = httpx.post(f"{service.url}/v1/jobs", json=body, headers=ALICE, timeout=60)
    assert r.status_code == 202, r.text
    deadline = time.time() + 240
    while time.time() < deadline:
        job = httpx.get(f"{service.url}/v1/jobs/{r.json()['id']}", headers=ALICE, timeout=10)
        if job.json()["state"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.3)
    assert job.json()["state"] == "succeeded", job.text[:500]
