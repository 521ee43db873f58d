"""Redis connections that give up within a deadline, for the API: a command's retries stop
when its time is spent, and a host name is resolved within the connect timeout (the
socket's own timeouts do not cover the resolver, which can wait many seconds for a name
that a cluster's DNS no longer knows)."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import redis.connection
from redis.backoff import ConstantBackoff
from redis.retry import Retry

T = TypeVar("T")
# resolutions run here; a hung one holds one of these threads, not the caller's
_RESOLVER = ThreadPoolExecutor(max_workers=4, thread_name_prefix="resolve")


class DeadlineRetry(Retry):
    """Retries the supported errors every `step` s while `budget` s since the first try
    leave room for another, then raises the last error."""

    def __init__(self, step: float, budget: float, supported_errors: tuple[type[Exception], ...]):
        super().__init__(ConstantBackoff(step), 1_000_000, supported_errors=supported_errors)
        self.step, self.budget = step, budget

    def call_with_retry(
        self,
        do: Callable[[], T],
        fail: Callable[..., Any],
        is_retryable: Any = None,
        with_failure_count: bool = False,
    ) -> T:
        end = time.monotonic() + self.budget
        failures = 0
        while True:
            try:
                return do()
            except self._supported_errors as error:
                failures += 1
                if with_failure_count:
                    fail(error, failures)
                else:
                    fail(error)
                if (is_retryable is not None and not is_retryable(error)) or (
                    time.monotonic() + self.step >= end
                ):
                    raise
                time.sleep(self.step)


def resolve(host: str, port: int, timeout: float | None) -> str:
    """The first address of host (as getaddrinfo orders them), or TimeoutError after
    timeout s (None: no limit), or socket.gaierror."""
    future = _RESOLVER.submit(socket.getaddrinfo, host, port, 0, socket.SOCK_STREAM)
    try:
        infos = future.result(timeout)
    except TimeoutError:  # (concurrent.futures' is the builtin)
        raise TimeoutError(f"resolving {host!r} took over {timeout:g} s") from None
    return str(infos[0][4][0])


class BoundedConnection(redis.connection.Connection):
    """A TCP connection whose host name is resolved within socket_connect_timeout."""

    def _connect(self) -> socket.socket:
        name = self.host
        self.host = resolve(name, self.port, self.socket_connect_timeout)
        try:
            return super()._connect()
        finally:
            self.host = name
