"""The workers' heartbeats and the service's counters in the store; a part of JobStore."""

from __future__ import annotations

import json
from typing import Any

from worker.keys import P
from worker.keys import dumps as _j


class Workers:
    """Worker heartbeats and metrics; needs the client `r`."""

    r: Any

    def heartbeat(self, name: str, ttl: float, instance: str = "", concurrency: int = 1) -> None:
        """Worker `name` (the process `instance`, running `concurrency` tasks at a time) is
        alive for the next ttl seconds."""
        pipe = self.r.pipeline(transaction=False)
        pipe.set(
            f"{P}worker:{name}",
            _j({"instance": instance, "concurrency": concurrency}),
            px=int(ttl * 1000),
        )
        pipe.sadd(f"{P}workers", name)
        pipe.execute()

    def forget_worker(self, name: str, instance: str) -> None:
        """A worker stopping cleanly: its leases count as abandoned at once."""
        raw = self.r.get(f"{P}worker:{name}")
        if raw is not None and json.loads(raw)["instance"] == instance:
            self.r.delete(f"{P}worker:{name}")

    def live_workers(self) -> dict[str, dict[str, Any]]:
        """name -> {instance, concurrency} of the workers whose heartbeat has not expired
        (the names of expired ones are dropped)."""
        names = sorted(n.decode() for n in self.r.smembers(f"{P}workers"))
        if not names:
            return {}
        values = self.r.mget([f"{P}worker:{n}" for n in names])
        gone = [n for n, v in zip(names, values, strict=True) if v is None]
        if gone:
            self.r.srem(f"{P}workers", *gone)
        return {n: json.loads(v) for n, v in zip(names, values, strict=True) if v is not None}

    def workers(self) -> list[str]:
        return sorted(self.live_workers())

    def metrics(self) -> dict[str, float]:
        raw = self.r.hgetall(f"{P}metrics")
        return {k.decode(): float(v) for k, v in raw.items()}
