"""Job, workspace and event state in Redis: everything any API or worker process needs.

Keys (prefix crd:): ws:{id} (owner, summary, targets), job:{id} (status hash), job:{id}:run
(the Run state after the last recorded generation), job:{id}:pop:{g} (generation g's
designs), job:{id}:res:{g} (index -> evaluation; written with HSETNX so a duplicate task
cannot count twice), job:{id}:events (a stream; its ids are the SSE event ids),
job:{id}:result, owner:{o}:jobs, idem:{o}:{key}, jobs:all, jobs:active, workers:{name}
(heartbeats with a TTL) and metrics. Nothing expires unless noted.
"""

from __future__ import annotations

import io
import json
import time
import uuid
from collections.abc import Sequence
from typing import Any

import numpy as np
import redis

from core.workspace import Workspace
from worker.states import FINAL, STATES

P = "crd:"

_TRANSITION = """
local s = redis.call('HGET', KEYS[1], 'state')
if (not s) or FINAL_TEST then return 0 end
for k, v in pairs(cjson.decode(ARGV[1])) do redis.call('HSET', KEYS[1], k, v) end
for _, e in ipairs(cjson.decode(ARGV[2])) do
  redis.call('XADD', KEYS[2], '*', 'event', e[1], 'data', e[2])
end
return 1
""".replace("FINAL_TEST", " or ".join(f"s == '{s}'" for s in FINAL))

# store one evaluation once, count it once, and report how many of its generation are in
_RECORD = """
local new = redis.call('HSETNX', KEYS[2], ARGV[1], ARGV[2])
local count = redis.call('HLEN', KEYS[2])
redis.call('HSET', KEYS[1], 'progress_at', ARGV[3])
if new == 1 then
  redis.call('HINCRBY', KEYS[1], 'evaluations_done', 1)
  redis.call('HINCRBY', KEYS[3], 'evaluations', 1)
  redis.call('HINCRBYFLOAT', KEYS[3], 'eval_seconds', ARGV[4])
end
return {new, count}
"""


def _j(v: Any) -> str:
    return json.dumps(v, allow_nan=False)


class JobStore:
    def __init__(self, client: redis.Redis):
        # redis-py's response types are unions of every reply type: typed loosely here, the
        # tests check the values
        self.r: Any = client
        self._record = client.register_script(_RECORD)

    @classmethod
    def from_url(cls, url: str) -> JobStore:
        return cls(redis.Redis.from_url(url, socket_timeout=10, socket_connect_timeout=5))

    def ping(self) -> bool:
        try:
            return bool(self.r.ping())
        except redis.RedisError:
            return False

    # ---------------------------------------------------------------- workspaces
    def put_workspace(self, owner: str, ws: Workspace) -> dict[str, Any]:
        """Store a whole workspace (targets and their grid) under a new id; its summary."""
        wid = uuid.uuid4().hex
        buf = io.BytesIO()
        arrays = {"points": ws.points, "origin": ws.origin, "shape": np.asarray(ws.shape)}
        if ws.index is not None:
            arrays["index"] = ws.index
        np.savez(buf, allow_pickle=False, **arrays)
        summary = {"id": wid, **ws.to_dict()}
        meta = {"pitch": ws.pitch, "kind": ws.kind, "source": ws.source, "bodies": ws.bodies,
                "volume": ws.volume}  # fmt: skip
        self.r.hset(
            f"{P}ws:{wid}",
            mapping={"owner": owner, "summary": _j(summary), "meta": _j(meta),
                     "arrays": buf.getvalue()},
        )  # fmt: skip
        return summary

    def workspace_summary(self, owner: str, wid: str) -> dict[str, Any] | None:
        """The summary of owner's workspace wid (None if missing or someone else's)."""
        owner_b, summary = self.r.hmget(f"{P}ws:{wid}", ["owner", "summary"])
        if owner_b is None or owner_b.decode() != owner:
            return None
        return json.loads(summary)

    def workspace(self, wid: str) -> Workspace | None:
        meta, raw = self.r.hmget(f"{P}ws:{wid}", ["meta", "arrays"])
        if raw is None:
            return None
        a = np.load(io.BytesIO(raw), allow_pickle=False)
        return Workspace(
            points=a["points"], origin=a["origin"], shape=tuple(a["shape"].tolist()),
            index=a["index"] if "index" in a.files else None, **json.loads(meta),
        )  # fmt: skip

    # ---------------------------------------------------------------- jobs
    def create_job(
        self,
        owner: str,
        spec: dict[str, Any],
        total: int,
        idempotency_key: str | None = None,
        info: dict[str, Any] | None = None,
    ) -> tuple[str, bool]:
        """(job id, created). The same idempotency key of one owner gives the same job.
        info: what clients show of the job besides its spec (objective, unit, variables)."""
        jid = uuid.uuid4().hex
        if idempotency_key:
            key = f"{P}idem:{owner}:{idempotency_key}"
            if not self.r.set(key, jid, nx=True):
                return self.r.get(key).decode(), False
        now = time.time()
        pipe = self.r.pipeline()
        pipe.hset(
            f"{P}job:{jid}",
            mapping={"id": jid, "owner": owner, "state": "queued", "spec": _j(spec),
                     "created_at": repr(now), "updated_at": repr(now), "generation": 0,
                     "evaluations_done": 0, "evaluations_total": total,
                     "info": _j(info or {})},
        )  # fmt: skip
        pipe.zadd(f"{P}owner:{owner}:jobs", {jid: now})
        pipe.sadd(f"{P}jobs:all", jid)
        pipe.sadd(f"{P}jobs:active", jid)
        pipe.execute()
        return jid, True

    def job(self, jid: str) -> dict[str, Any] | None:
        raw = self.r.hgetall(f"{P}job:{jid}")
        if not raw:
            return None
        d = {k.decode(): v.decode() for k, v in raw.items()}
        out: dict[str, Any] = {
            "id": d["id"],
            "owner": d["owner"],
            "state": d["state"],
            "spec": json.loads(d["spec"]),
            "created_at": float(d["created_at"]),
            "updated_at": float(d["updated_at"]),
            "generation": int(d["generation"]),
            "evaluations_done": int(d["evaluations_done"]),
            "evaluations_total": int(d["evaluations_total"]),
            "cancel_requested": d.get("cancel_requested") == "1",
            "generation_started": float(d.get("generation_started", d["created_at"])),
            "error": d.get("error"),
            "best": json.loads(d["best"]) if d.get("best") else None,
            "info": json.loads(d.get("info", "{}")),
        }
        return out

    def owned_job(self, owner: str, jid: str) -> dict[str, Any] | None:
        """The job if it exists and belongs to owner (others' jobs look like missing ones)."""
        j = self.job(jid)
        return j if j is not None and j["owner"] == owner else None

    def list_jobs(self, owner: str) -> list[dict[str, Any]]:
        ids = [i.decode() for i in self.r.zrange(f"{P}owner:{owner}:jobs", 0, -1)]
        return [j for j in (self.job(i) for i in ids) if j is not None]

    def update_job(self, jid: str, **fields: Any) -> None:
        enc = {k: (_j(v) if isinstance(v, dict | list) else v) for k, v in fields.items()}
        enc["updated_at"] = repr(time.time())
        self.r.hset(f"{P}job:{jid}", mapping=enc)
        if fields.get("state") in FINAL:
            self.r.srem(f"{P}jobs:active", jid)

    def transition(
        self, jid: str, events: Sequence[tuple[str, dict[str, Any]]] = (), **fields: Any
    ) -> bool:
        """Update the job and append its events only while it is not final, in one atomic
        step: a cancel racing the last generation has exactly one winner, and a reader never
        sees a final state before the events that go with it. Returns whether it happened."""
        enc = {k: (_j(v) if isinstance(v, dict | list) else str(v)) for k, v in fields.items()}
        enc["updated_at"] = repr(time.time())
        evs = [[kind, _j(data)] for kind, data in events]
        ok = self.r.eval(_TRANSITION, 2, f"{P}job:{jid}", f"{P}job:{jid}:events", _j(enc), _j(evs))
        if ok and fields.get("state") in FINAL:
            self.r.srem(f"{P}jobs:active", jid)
        return bool(ok)

    def cancel(self, jid: str) -> bool:
        """Cancel a queued or running job; False if it has already finished."""
        return self.transition(
            jid, [("state", {"state": "cancelled"})], state="cancelled", cancel_requested="1"
        )

    def spec(self, jid: str) -> dict[str, Any] | None:
        raw = self.r.hget(f"{P}job:{jid}", "spec")
        return None if raw is None else json.loads(raw)

    def state(self, jid: str) -> str | None:
        s = self.r.hget(f"{P}job:{jid}", "state")
        return None if s is None else s.decode()

    def cancel_requested(self, jid: str) -> bool:
        return self.r.hget(f"{P}job:{jid}", "cancel_requested") == b"1"

    def active_jobs(self) -> list[str]:
        return sorted(i.decode() for i in self.r.smembers(f"{P}jobs:active"))

    def jobs_by_state(self) -> dict[str, int]:
        ids = list(self.r.smembers(f"{P}jobs:all"))
        pipe = self.r.pipeline()
        for i in ids:
            pipe.hget(f"{P}job:{i.decode()}", "state")
        counts = dict.fromkeys(STATES, 0)
        for s in pipe.execute():
            if s is not None:
                counts[s.decode()] = counts.get(s.decode(), 0) + 1
        return counts

    # ---------------------------------------------------------------- run state
    def save_run(self, jid: str, state: dict[str, Any]) -> None:
        """Store a Run state without its evaluations: those are the generations' results
        (job:{id}:res:{g}) already, so a generation's save does not grow with the run. The
        history is kept apart too: snapshots read it alone."""
        head = {k: v for k, v in state.items() if k != "evaluations"}
        pipe = self.r.pipeline(transaction=True)
        pipe.set(f"{P}job:{jid}:run", _j(head))
        pipe.set(f"{P}job:{jid}:history", _j(state["history"]))
        pipe.execute()

    def history(self, jid: str) -> list[dict[str, Any]]:
        raw = self.r.get(f"{P}job:{jid}:history")
        return [] if raw is None else json.loads(raw)

    def load_run(self, jid: str, evaluations: bool = True) -> dict[str, Any] | None:
        """The Run state saved last, with the results of its recorded generations as its
        evaluations (in generation and index order) unless evaluations is False."""
        raw = self.r.get(f"{P}job:{jid}:run")
        if raw is None:
            return None
        state = json.loads(raw)
        if evaluations:
            pipe = self.r.pipeline(transaction=False)
            for g in range(len(state["history"])):
                pipe.hgetall(f"{P}job:{jid}:res:{g}")
            state["evaluations"] = [
                json.loads(res[k]) for res in pipe.execute() for k in sorted(res, key=int)
            ]
        return state

    def put_population(self, jid: str, g: int, X: np.ndarray) -> None:
        self.r.set(f"{P}job:{jid}:pop:{g}", _j(np.asarray(X, dtype=float).tolist()))

    def population(self, jid: str, g: int) -> np.ndarray | None:
        raw = self.r.get(f"{P}job:{jid}:pop:{g}")
        return None if raw is None else np.array(json.loads(raw), dtype=float)

    def record_result(self, jid: str, g: int, i: int, record: dict[str, Any]) -> tuple[bool, int]:
        """Store evaluation (g, i) once and mark progress. Returns (stored now, results
        recorded for g); one atomic script and one round trip, so exactly one writer sees
        the last result arrive and the counters count each evaluation once."""
        new, count = self._record(
            keys=[f"{P}job:{jid}", f"{P}job:{jid}:res:{g}", f"{P}metrics"],
            args=[str(i), _j(record), repr(time.time()), repr(float(record.get("seconds", 0)))],
        )
        return bool(new), int(count)

    def before_evaluation(self, jid: str, g: int, i: int) -> tuple[bool, bool, int]:
        """(runnable, evaluation (g, i) already stored, results recorded for g): what a
        worker checks before evaluating, in one round trip."""
        pipe = self.r.pipeline(transaction=False)
        pipe.hmget(f"{P}job:{jid}", ["state", "cancel_requested"])
        pipe.hexists(f"{P}job:{jid}:res:{g}", str(i))
        pipe.hlen(f"{P}job:{jid}:res:{g}")
        (state, cancel), done, count = pipe.execute()
        runnable = state is not None and state.decode() not in FINAL and cancel != b"1"
        return runnable, bool(done), int(count)

    def results(self, jid: str, g: int) -> dict[int, dict[str, Any]]:
        raw = self.r.hgetall(f"{P}job:{jid}:res:{g}")
        return {int(k): json.loads(v) for k, v in raw.items()}

    def put_result(self, jid: str, result: dict[str, Any]) -> None:
        self.r.set(f"{P}job:{jid}:result", _j(result))

    def result(self, jid: str) -> dict[str, Any] | None:
        raw = self.r.get(f"{P}job:{jid}:result")
        return None if raw is None else json.loads(raw)

    # ---------------------------------------------------------------- locks, progress marks
    def lock(self, name: str, ttl: float) -> str | None:
        token = uuid.uuid4().hex
        ok = self.r.set(f"{P}lock:{name}", token, nx=True, px=int(ttl * 1000))
        return token if ok else None

    def unlock(self, name: str, token: str) -> None:
        # delete only our own lock (it may have expired and been taken by someone else)
        self.r.eval(
            "if redis.call('get', KEYS[1]) == ARGV[1] then return redis.call('del', KEYS[1]) "
            "end return 0",
            1,
            f"{P}lock:{name}",
            token,
        )

    def touch(self, jid: str) -> None:
        """Mark progress on a job (the watchdog measures stalls from the last mark)."""
        self.r.hset(f"{P}job:{jid}", "progress_at", repr(time.time()))

    def progress_at(self, jid: str) -> float:
        v = self.r.hget(f"{P}job:{jid}", "progress_at")
        return float(v) if v is not None else 0.0

    # ---------------------------------------------------------------- events
    def add_event(self, jid: str, kind: str, data: dict[str, Any]) -> str:
        eid = self.r.xadd(f"{P}job:{jid}:events", {"event": kind, "data": _j(data)})
        return eid.decode()

    def events(
        self, jid: str, after: str = "0-0", block_ms: int | None = None, count: int = 100
    ) -> list[tuple[str, str, dict[str, Any]]]:
        """Events after the given stream id: (id, kind, data)."""
        key = f"{P}job:{jid}:events"
        if block_ms is None:
            raw = self.r.xrange(key, min=f"({after}" if after != "0-0" else "-", count=count)
        else:
            got = self.r.xread({key: after}, count=count, block=block_ms)
            raw = got[0][1] if got else []
        out = []
        for eid, fields in raw:
            f = {k.decode(): v.decode() for k, v in fields.items()}
            out.append((eid.decode(), f["event"], json.loads(f["data"])))
        return out

    # ---------------------------------------------------------------- workers, metrics
    def heartbeat(self, name: str, ttl: int) -> None:
        self.r.set(f"{P}workers:{name}", repr(time.time()), ex=ttl)

    def workers(self) -> list[str]:
        return sorted(k.decode()[len(f"{P}workers:") :] for k in self.r.scan_iter(f"{P}workers:*"))

    def metrics(self) -> dict[str, float]:
        raw = self.r.hgetall(f"{P}metrics")
        return {k.decode(): float(v) for k, v in raw.items()}
