"""Constants and small helpers shared by the API tests (a unique module name: tests/ has no
packages, and `api` is the application)."""

from __future__ import annotations

from typing import Any

from fastapi.testclient import TestClient

TOKENS = {"tok-alice-123456": "alice", "tok-bob-1234567": "bob"}
ALICE = {"Authorization": "Bearer tok-alice-123456"}
BOB = {"Authorization": "Bearer tok-bob-1234567"}
QUEUE = "crdesign"  # the Celery queue: a Redis list of start messages
JOB: dict[str, Any] = {
    "problem": {"workspace": {"builtin": "mobile_platform"}},
    "population": 10,
    "generations": 3,
    "seed": 2,
}
ROBOT = {  # two joints, four free lengths
    "joints": [
        {"base": [4, 30], "spine": [2, 30], "r_min": 10},
        {"spine": [2, 25], "top": [10, 40], "r_min": 8},
    ]
}


def submit(client: TestClient, body: dict[str, Any] | None = None, **headers: str) -> Any:
    r = client.post("/v1/jobs", json=JOB if body is None else body, headers={**ALICE, **headers})
    assert r.status_code == 202, r.text
    return r.json()
