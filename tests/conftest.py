"""Shared fixtures: a private redis-server on a free loopback port."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from support import RedisServer, running


@pytest.fixture(scope="session")
def redis_server(tmp_path_factory) -> Iterator[RedisServer]:
    yield from running(RedisServer(tmp_path_factory.mktemp("redis")))
