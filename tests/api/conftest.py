"""The API against a private redis-server; no workers run, so created jobs stay queued."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from api_helpers import TOKENS
from fastapi.testclient import TestClient
from support import RedisServer, running

from worker.settings import Settings, get_settings
from worker.store import JobStore


@pytest.fixture(scope="session")
def redis_url(tmp_path_factory) -> Iterator[str]:
    for server in running(RedisServer(tmp_path_factory.mktemp("redis"), appendonly=False)):
        yield server.url


@pytest.fixture()
def store(redis_url, monkeypatch) -> Iterator[JobStore]:
    monkeypatch.setenv("CRDESIGN_REDIS_URL", redis_url)
    monkeypatch.setenv("CRDESIGN_API_TOKENS", json.dumps(TOKENS))
    get_settings.cache_clear()
    s = JobStore.from_url(redis_url)
    s.r.flushdb()
    yield s
    get_settings.cache_clear()


@pytest.fixture()
def make_client(store) -> Iterator[Callable[..., TestClient]]:
    """make_client(**settings) -> a TestClient of an app with the environment's settings
    and these overrides."""
    from api.main import create_app  # after the environment is set

    clients: list[TestClient] = []

    def make(**overrides: Any) -> TestClient:
        client = TestClient(create_app(Settings(**overrides)))
        client.__enter__()
        clients.append(client)
        return client

    yield make
    for c in clients:
        c.__exit__(None, None, None)


@pytest.fixture()
def client(make_client) -> TestClient:
    return make_client()
