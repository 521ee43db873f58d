"""A finished run's whole state kept for a resume, and a cancelled run's best so far stored
once a worker has certified it (worker.engine.settle_cancelled); a part of JobStore."""

from __future__ import annotations

import json
import zlib
from collections.abc import Sequence
from typing import Any

from worker.keys import P
from worker.keys import dumps as _j


class SavedRuns:
    """Saved run states; needs the client `r` and the `retention`."""

    r: Any
    retention: int

    def save_run(self, jid: str, state: dict[str, Any]) -> None:
        """Keep a finished run's whole state (its evaluations too) for a resume or a run
        longer, compressed, for the retention time."""
        packed = zlib.compress(_j(state).encode(), 6)
        self.r.set(f"{P}job:{jid}:saved", packed, ex=int(self.retention) or None)

    def saved_run(self, jid: str) -> dict[str, Any] | None:
        raw = self.r.get(f"{P}job:{jid}:saved")
        return None if raw is None else json.loads(zlib.decompress(raw))

    def settle_cancelled(
        self, jid: str, result: dict[str, Any] | None, state: dict[str, Any] | None
    ) -> None:
        """A cancelled run's best-so-far result and saved state stored (living as long as
        the job), and the run state and per-generation records it was made from deleted."""
        job = f"{P}job:{jid}"
        at = self.r.pexpiretime(job)  # when the job expires (ms since the epoch; < 0: never)
        if state is not None:
            self.save_run(jid, state)
        pipe = self.r.pipeline()
        if result is not None:
            pipe.set(f"{job}:result", _j(result), pxat=at if at > 0 else None, nx=True)
        if state is not None and at > 0:
            pipe.pexpireat(f"{job}:saved", at)
        generations = 0 if state is None else len(state["history"])
        per_generation = [f"{job}:{k}:{g}" for g in range(generations + 1) for k in ("pop", "res")]
        pipe.delete(f"{job}:run", *per_generation)
        pipe.execute()

    def unsettled(self, jid: str) -> bool:
        """Whether a cancelled run still waits for settle_cancelled (its run state is kept)."""
        return bool(self.r.exists(f"{P}job:{jid}:run"))

    def seed_results(self, jid: str, evaluations: Sequence[dict[str, Any]]) -> None:
        """The evaluations of a resumed run's earlier generations, as its own recorded ones
        (load_run reads them back); they expire with the retention time if the job never
        starts, and go with its other per-generation records when it ends."""
        by_g: dict[int, dict[str, str]] = {}
        for e in evaluations:
            by_g.setdefault(int(e["generation"]), {})[str(e["index"])] = _j(e)
        pipe = self.r.pipeline()
        for g, records in by_g.items():
            pipe.hset(f"{P}job:{jid}:res:{g}", mapping=records)
            if self.retention:
                pipe.expire(f"{P}job:{jid}:res:{g}", int(self.retention))
        pipe.execute()
