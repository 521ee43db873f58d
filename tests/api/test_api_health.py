"""Tokens, health, readiness and metrics."""

import pytest
from api_helpers import ALICE, JOB, submit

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
