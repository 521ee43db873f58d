"""A worker's liveness probe: ``python -m worker.alive [--name NAME]`` exits 0 while the
worker of this host (Celery's default name, ``celery@<host name>``, or NAME as given to
``crdesign worker --name``) has a heartbeat in Redis, and 1 when it has none: its heartbeat
thread, which renews the key every heartbeat_interval s for heartbeat_ttl s, has stopped.

With Redis unreachable the probe cannot tell and exits 0: restarting the worker would not
bring Redis back, and the worker rides out an outage by itself. A refused password exits 1
(the worker cannot work with it either). Kept small for a probe that runs every few seconds:
it imports neither Celery, the job store nor the settings (pydantic), and reads the Redis URL
from CRDESIGN_REDIS_URL as the settings do.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys

import redis
from redis.backoff import NoBackoff
from redis.retry import Retry

# JobStore.heartbeat's key (worker/store.py: the "crd:" prefix, then worker:{name})
HEARTBEAT_KEY = "crd:worker:{name}"
TIMEOUT = 2.0  # s for connecting and for the one command
DEFAULT_URL = "redis://127.0.0.1:6379/0"  # Settings.redis_url's default


def default_name() -> str:
    """The name Celery gives a worker started without --hostname."""
    return f"celery@{socket.gethostname()}"


def check(url: str, name: str, timeout: float = TIMEOUT) -> tuple[int, str]:
    """(exit code, what was found) for the worker `name` on the Redis at `url`."""
    # one try: the probe's own timeout must not be spent on retries
    client = redis.Redis.from_url(
        url, socket_timeout=timeout, socket_connect_timeout=timeout, retry=Retry(NoBackoff(), 0)
    )
    try:
        ttl_ms = client.pttl(HEARTBEAT_KEY.format(name=name))
    except redis.AuthenticationError as exc:
        return 1, f"Redis refused the credentials: {exc}"
    except (redis.ConnectionError, redis.TimeoutError) as exc:
        return 0, f"Redis unreachable, {name} not judged: {exc}"
    except redis.ResponseError as exc:  # NOAUTH when the URL has no password, and the like
        return 1, f"Redis refused the check: {exc}"
    finally:
        client.close()
    if ttl_ms is None or ttl_ms < 0:  # -2: no key (expired or never set); -1: no expiry
        return 1, f"{name}: no live heartbeat"
    return 0, f"{name}: heartbeat fresh for {ttl_ms} ms more"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m worker.alive", description=__doc__)
    parser.add_argument("--name", help="the worker's name (default: Celery's for this host)")
    args = parser.parse_args(argv)
    code, message = check(
        os.environ.get("CRDESIGN_REDIS_URL", DEFAULT_URL), args.name or default_name()
    )
    print(message, file=sys.stdout if code == 0 else sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
