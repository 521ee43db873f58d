"""System-test settings for the local service (api.local): tokens; recovery as deployed."""

from __future__ import annotations

from pathlib import Path

from api.local import Service

TOKENS = {"tok-alice-0123456789": "alice", "tok-bob-0123456789ab": "bob"}
ALICE = {"Authorization": "Bearer tok-alice-0123456789"}
BOB = {"Authorization": "Bearer tok-bob-0123456789ab"}
# the heartbeat, watchdog and stall settings are the defaults a deployment runs with
ENV = {
    "CRDESIGN_SSE_HEARTBEAT": "1",
    "CRDESIGN_MAX_POPULATION": "200",
}


def make_service(workdir: Path, n_workers: int = 2) -> Service:
    return Service(workdir, n_workers, tokens=TOKENS, extra_env=ENV)
