"""Test support: the local Redis server of api.local, and running a fixture's server."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Protocol, TypeVar

from api.local import RedisServer, free_port

__all__ = ["RedisServer", "free_port", "running"]


class _Startable(Protocol):
    def start(self) -> None: ...
    def stop(self) -> None: ...


S = TypeVar("S", bound=_Startable)


def running(server: S) -> Iterator[S]:
    """For a fixture to `yield from`: server started, and stopped afterwards, also when its
    start failed half-way (a Service or a RedisServer stops what it had started)."""
    try:
        server.start()
        yield server
    finally:
        server.stop()
