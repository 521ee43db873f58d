"""System-test settings for the local service (api.local): tokens and fast watchdog."""

from __future__ import annotations

from pathlib import Path

from api.local import Service

TOKENS = {"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}
ALICE = {"Authorization": "Bearer tok-alice-0123456789"}
BOB = {"Authorization": "Bearer tok-bob-0123456789ab"}
ENV = {
    "CRDESIGN_STALL_SECONDS": "4",
    "CRDESIGN_WATCHDOG_INTERVAL": "1",
    "CRDESIGN_SSE_HEARTBEAT": "1",
    "CRDESIGN_MAX_POPULATION": "200",
}


def make_service(workdir: Path, n_workers: int = 2) -> Service:
    return Service(workdir, n_workers, tokens=TOKENS, extra_env=ENV)
