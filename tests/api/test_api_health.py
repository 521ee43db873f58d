"""Tokens, health, readiness and metrics."""

import json

import pytest
from api_helpers import ALICE, JOB, QUEUE, submit

METRICS_TOKEN = "metrics-0123456789abcdef"
METRICS = {"Authorization": f"Bearer {METRICS_TOKEN}"}

PROTECTED = [
    ("get", "/v1/jobs"),
    ("post", "/v1/jobs"),
    ("get", "/v1/jobs/x"),
    ("get", "/v1/jobs/x/result"),
    ("post", "/v1/jobs/x/cancel"),
    ("get", "/v1/jobs/x/events"),
    ("post", "/v1/workspaces"),
    ("get", "/v1/workspaces/x"),
]


@pytest.mark.parametrize("method, path", PROTECTED)
@pytest.mark.parametrize(
    "headers",
    [{}, {"Authorization": "Bearer tok-mallory-123"}, {"Authorization": "Basic tok-alice-123456"}],
)
def test_a_known_bearer_token_is_required(client, method, path, headers):
    r = client.request(method, path, headers=headers, json=JOB)
    assert r.status_code == 401
    assert r.json() == {"detail": "missing or invalid API token"}
    assert r.headers["www-authenticate"] == "Bearer"


def test_healthz(client):
    r = client.get("/healthz")
    assert (r.status_code, r.json()) == (200, {"status": "ok"})


def test_readyz_needs_redis_not_a_worker(client, store):
    """Ready to serve with Redis alone; /readyz/workers says whether jobs can run."""
    r = client.get("/readyz")
    assert (r.status_code, r.json()) == (200, {"redis": True, "workers": 0})
    r = client.get("/readyz/workers")
    assert (r.status_code, r.json()) == (503, {"redis": True, "workers": 0})
    store.heartbeat("w1@host-a", 30)
    for path in ("/readyz", "/readyz/workers"):
        r = client.get(path)
        assert (r.status_code, r.json()) == (200, {"redis": True, "workers": 1})


def test_readyz_names_the_workers_to_the_metrics_token_only(make_client, store):
    client = make_client(metrics_token=METRICS_TOKEN)
    store.heartbeat("w1@host-a", 30)
    full = {"redis": True, "workers": 1, "worker_names": ["w1@host-a"]}
    assert client.get("/readyz", headers=METRICS).json() == full
    for headers in [{}, ALICE, {"Authorization": "Bearer not-the-metrics-token"}]:
        assert client.get("/readyz", headers=headers).json() == {"redis": True, "workers": 1}


@pytest.mark.parametrize("url", ["redis://127.0.0.1:1/0", "redis://redis.invalid:6379/0"])
def test_readyz_without_redis(make_client, url):
    client = make_client(redis_url=url)
    for path in ("/readyz", "/readyz/workers"):
        r = client.get(path)
        assert (r.status_code, r.json()) == (503, {"redis": False, "workers": 0})


def test_metrics_count_jobs_by_state_and_evaluations(client, store):
    for _ in range(3):
        submit(client)
    jid = submit(client)["id"]
    assert client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE).status_code == 202
    store.r.hincrby("crd:metrics", "evaluations", 7)
    store.r.hincrbyfloat("crd:metrics", "eval_seconds", 2.5)
    r = client.get("/metrics")
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/plain")
    lines = set(r.text.splitlines())
    for state, n in [("queued", 3), ("running", 0), ("succeeded", 0), ("failed", 0),
                     ("cancelled", 1)]:  # fmt: skip
        assert f'crdesign_jobs{{state="{state}"}} {n:.1f}' in lines
    assert "crdesign_evaluations_total 7.0" in lines
    assert "crdesign_evaluation_seconds_total 2.5" in lines
    assert "# TYPE crdesign_jobs gauge" in lines
    assert "# TYPE crdesign_evaluations_total counter" in lines
    assert "alice" not in r.text and "crdesign_worker_up" not in r.text


def test_metrics_per_owner_and_workers_with_the_metrics_token(make_client, store):
    client = make_client(metrics_token=METRICS_TOKEN)
    for _ in range(2):
        submit(client)
    store.heartbeat("w1@host-a", 30)
    assert "owner" not in client.get("/metrics", headers=ALICE).text
    lines = set(client.get("/metrics", headers=METRICS).text.splitlines())
    assert 'crdesign_owner_active_jobs{owner="alice"} 2.0' in lines
    assert 'crdesign_owner_active_jobs{owner="bob"} 0.0' in lines
    assert 'crdesign_worker_up{worker="w1@host-a"} 1.0' in lines
    assert 'crdesign_jobs{state="queued"} 2.0' in lines


def test_the_module_app_and_its_docs(client):
    from api.main import app

    assert client.get("/docs").status_code == 200

    assert app.title == "crdesign"
    schema = app.openapi()
    assert {"/v1/jobs", "/v1/jobs/{job_id}/events", "/v1/workspaces", "/metrics"} <= set(
        schema["paths"]
    )
    assert "JobCreate" in schema["components"]["schemas"]


def assert_scraped(client, samples):
    """/metrics's lines (a set), after checking that each sample is one of them."""
    lines = set(client.get("/metrics").text.splitlines())
    for sample in samples:
        assert sample in lines, sample
    return lines


def test_metrics_count_http_requests_by_route_template_and_status(client):
    """Per-process HTTP figures after known traffic, by route template (a job's id is not
    a label), with the process collector's figures next to them."""
    for _ in range(3):
        assert client.get("/healthz").status_code == 200
    assert client.get("/v1/jobs").status_code == 401
    jid = submit(client)["id"]
    assert client.get(f"/v1/jobs/{jid}", headers=ALICE).status_code == 200
    assert client.get(f"/v1/jobs/{'0' * 32}", headers=ALICE).status_code == 404
    assert client.get("/no/such/path").status_code == 404
    lines = assert_scraped(
        client,
        [
            'crdesign_http_requests_total{method="GET",route="/healthz",status="200"} 3.0',
            'crdesign_http_requests_total{method="GET",route="/v1/jobs",status="401"} 1.0',
            'crdesign_http_requests_total{method="POST",route="/v1/jobs",status="202"} 1.0',
            'crdesign_http_requests_total{method="GET",route="/v1/jobs/{job_id}",status="200"} 1.0',
            'crdesign_http_requests_total{method="GET",route="/v1/jobs/{job_id}",status="404"} 1.0',
            'crdesign_http_requests_total{method="GET",route="unmatched",status="404"} 1.0',
            'crdesign_http_request_duration_seconds_count{method="GET",route="/healthz"} 3.0',
            'crdesign_http_request_duration_seconds_bucket{le="+Inf",method="GET",'
            'route="/healthz"} 3.0',
            "# TYPE process_resident_memory_bytes gauge",
            "# TYPE python_gc_collections_total counter",
        ],
    )
    assert not any(jid in line for line in lines)


def test_metrics_queue_depth_and_latency_histograms(client, store):
    """Two queued jobs: two start messages in the broker's queue (no worker takes them);
    one is cancelled before it started, so no run time is recorded for it."""
    jobs = [submit(client)["id"] for _ in range(2)]
    assert client.post(f"/v1/jobs/{jobs[1]}/cancel", headers=ALICE).status_code == 202
    from worker import metrics

    for seconds in (0.02, 0.3, 7.0):  # what a worker records with each evaluation's result
        bucket = f"{metrics.EVAL}:le:{metrics.bound(seconds, metrics.EVAL_BUCKETS)}"
        store.r.hincrby("crd:metrics", bucket, 1)
        store.r.hincrby("crd:metrics", "evaluations", 1)
        store.r.hincrbyfloat("crd:metrics", "eval_seconds", seconds)
    metrics.job_started(store, store.job(jobs[0]), store.job(jobs[0])["created_at"] + 4.0)
    assert_scraped(
        client,
        [
            'crdesign_queue_messages{queue="crdesign"} 2.0',
            "crdesign_pending_messages 0.0",
            "crdesign_leased_messages 0.0",
            "crdesign_workers 0.0",
            'crdesign_evaluation_duration_seconds_bucket{le="0.01"} 0.0',
            'crdesign_evaluation_duration_seconds_bucket{le="0.025"} 1.0',
            'crdesign_evaluation_duration_seconds_bucket{le="0.5"} 2.0',
            'crdesign_evaluation_duration_seconds_bucket{le="5"} 2.0',
            'crdesign_evaluation_duration_seconds_bucket{le="10"} 3.0',
            'crdesign_evaluation_duration_seconds_bucket{le="+Inf"} 3.0',
            "crdesign_evaluation_duration_seconds_count 3.0",
            "crdesign_evaluation_duration_seconds_sum 7.32",
            'crdesign_job_queue_seconds_bucket{le="2"} 0.0',
            'crdesign_job_queue_seconds_bucket{le="5"} 1.0',
            "crdesign_job_queue_seconds_count 1.0",
            "crdesign_job_queue_seconds_sum 4.0",
            'crdesign_job_run_seconds_count{state="cancelled"} 0.0',
            'crdesign_job_run_seconds_count{state="succeeded"} 0.0',
            "# TYPE crdesign_job_run_seconds histogram",
        ],
    )


@pytest.mark.parametrize(
    "given, kept",
    [("req-123_abc.DEF:9", True), ("", False), ("x" * 129, False), ("a b", False)],
)
def test_the_request_id_is_the_clients_or_a_new_one(client, given, kept):
    headers = {"X-Request-ID": given} if given else {}
    for path, h in [("/healthz", {}), ("/v1/jobs", ALICE), ("/v1/jobs", {})]:
        r = client.get(path, headers={**headers, **h})
        rid = r.headers["x-request-id"]
        if kept:
            assert rid == given
        else:
            assert len(rid) == 32 and int(rid, 16) >= 0


def test_a_submissions_request_id_travels_with_its_start_message(client, store):
    submit(client, **{"X-Request-ID": "sub-9"})
    message = json.loads(store.r.lindex(QUEUE, 0))
    assert message["headers"]["request_id"] == "sub-9"
