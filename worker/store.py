"""Job, workspace and event state in Redis: everything any API or worker process needs.

Keys (prefix crd:):

- ws:{id} (owner, summary, targets); ws:{id}:jobs (the live jobs that use it);
  owner:{o}:uploads (the owner's uploads and their bytes, for the quota)
- job:{id} (status hash), job:{id}:run (the Run state after the last recorded generation),
  job:{id}:history, job:{id}:pop:{g} (generation g's designs), job:{id}:res:{g} (index ->
  evaluation; written with HSETNX so a duplicate task cannot count twice), job:{id}:pending
  (evaluation messages not yet handed to the broker), job:{id}:events (a stream; its ids are
  the SSE event ids), job:{id}:result, job:{id}:saved (a finished run's whole state,
  compressed, for a resume)
- owner:{o}:jobs (all of an owner's jobs), owner:{o}:active (queued or running ones),
  owner:{o}:work (job -> the target evaluations it holds of the owner's compute budget),
  idem:{o}:{key}, jobs:all, jobs:active, jobs:expiry (when a finished job's index entries go)
- leases (message id -> its lease: the job, generation and indices, who runs it since when,
  how often it was started); sched:owners and sched:owner:{o} (round-robin rotations of the
  owners and jobs with pending messages)
- workers (names), worker:{name} (a heartbeat with a TTL: the process instance, its pool size)
- metrics, lock:{name}

The atomic steps are Lua scripts in worker/lua/ (one file each, read once at import). The
uploads' methods are in worker.uploads, the saved runs' in worker.saved, the heartbeats' and
metrics' in worker.workers, the prefix and the JSON encoding in worker.keys.

When a job finishes, its per-generation keys, run state and pending messages are deleted
(a cancelled run's once its best so far is certified and saved) and the rest (status,
history, events, result, saved state) expires after the retention time; an upload expires
the retention time after the last live job that uses it has finished.
"""

from __future__ import annotations

import json
import time
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import redis
from redis.backoff import ConstantBackoff
from redis.retry import Retry

from worker.deadline import BoundedConnection, DeadlineRetry
from worker.errors import BudgetExceeded, QuotaExceeded, WorkspaceGone
from worker.keys import P
from worker.keys import dumps as _j
from worker.saved import SavedRuns
from worker.states import FINAL, STATES
from worker.uploads import Uploads
from worker.workers import Workers

# lease states: handed to the broker, taken by a worker
QUEUED, RUNNING, UNSENT = "queued", "running", "unsent"

_FINAL_TEST = " or ".join(f"s == '{s}'" for s in FINAL)
_IS_FINAL = f"local function final(s) return (not s) or {_FINAL_TEST} end\n"

_LUA = Path(__file__).with_name("lua")  # package data (pyproject.toml)


def _script(name: str, *, final: bool = False, uploads: bool = False) -> str:
    """The Lua script worker/lua/{name}.lua, read once at import, after what it uses:
    final(s), whether a job state is final (made from FINAL), and uploads.lua."""
    head = _IS_FINAL if final else ""
    if uploads:
        head += _LUA.joinpath("uploads.lua").read_text()
    return head + _LUA.joinpath(f"{name}.lua").read_text()


# the store's atomic steps, each described at the top of its file
_CREATE = _script("create", final=True)
_COMMIT = _script("commit", final=True)
_FINISH = _script("finish", final=True, uploads=True)
_RECORD = _script("record", final=True)
_DELETE = _script("delete", uploads=True)
_RELEASE = _script("release")
_TAKE = _script("take", final=True)
_UNLOCK = _script("unlock")
_UNSENT = _script("unsent")
_PUT_UPLOAD = _script("put_upload")
_DELETE_UPLOAD = _script("delete_upload")


def decode_events(raw: Any) -> list[tuple[str, str, dict[str, Any]]]:
    """(event id, kind, data) of the entries a read of a job's event stream returned."""
    out = []
    for eid, fields in raw:
        f = {k.decode(): v.decode() for k, v in fields.items()}
        out.append((eid.decode(), f["event"], json.loads(f["data"])))
    return out


class JobStore(Uploads, SavedRuns, Workers):
    def __init__(self, client: redis.Redis, retention: float = 0.0):
        """retention: seconds a finished job (and an unused upload) is kept; 0 keeps them."""
        # redis-py's response types are unions of every reply type: typed loosely here, the
        # tests check the values
        self.r: Any = client
        self.retention = round(retention)
        self.timeout: float | None = None  # see from_url
        self._create = client.register_script(_CREATE)
        self._commit = client.register_script(_COMMIT)
        self._finish = client.register_script(_FINISH)
        self._record = client.register_script(_RECORD)
        self._release = client.register_script(_RELEASE)
        self._delete = client.register_script(_DELETE)
        self._take = client.register_script(_TAKE)
        self._unlock = client.register_script(_UNLOCK)
        self._unsent = client.register_script(_UNSENT)
        self._put_upload = client.register_script(_PUT_UPLOAD)
        self._delete_upload = client.register_script(_DELETE_UPLOAD)

    @classmethod
    def from_url(
        cls,
        url: str,
        retention: float = 0.0,
        patience: float = 0.0,
        timeout: float | None = None,
    ) -> JobStore:
        """patience: seconds a command keeps retrying while Redis is unreachable or loading
        (a restart), before it raises. timeout: seconds one command (or a connection) may
        take, after which it raises TimeoutError at once, without retrying (a hung or
        paused Redis; the API answers 503 then), and the patience is at most timeout too;
        None: 10 s, retried with the patience."""
        step = 0.25
        retried: list[type[Exception]] = [redis.ConnectionError, redis.BusyLoadingError]
        if timeout is None:
            retried.append(redis.TimeoutError)
            # (Retry's own default would retry timeouts too)
            retry = Retry(ConstantBackoff(step), int(patience / step), tuple(retried))
            bounded: dict[str, Any] = {}
        else:  # a command's tries and (over plain TCP) the host's resolution within timeout
            retry = DeadlineRetry(step, min(patience, timeout), tuple(retried))
            bounded = {"connection_class": BoundedConnection} if url.startswith("redis:") else {}
        client = redis.Redis.from_url(
            url,
            socket_timeout=timeout or 10,
            socket_connect_timeout=timeout or 5,
            retry=retry,
            retry_on_error=retried,
            **bounded,
        )
        store = cls(client, retention)
        store.timeout = timeout
        return store

    def ping(self) -> bool:
        try:
            return bool(self.r.ping())
        except redis.RedisError:
            return False

    # ---------------------------------------------------------------- jobs
    def create_job(
        self,
        owner: str,
        spec: dict[str, Any],
        total: int,
        idempotency_key: str | None = None,
        info: dict[str, Any] | None = None,
        max_active: int = 0,
        counted: bool = True,
        work: int = 0,
        max_work: int = 0,
    ) -> tuple[str, bool]:
        """(job id, created). The same idempotency key of one owner gives the same job.
        info: what clients show of the job besides its spec (objective, unit, variables).
        counted: whether the job takes one of its owner's active-job slots (a joint-count
        range's parent does not: its children do). work: its target evaluations, held from
        its owner's budget until it ends. Raises QuotaExceeded when the owner has max_active
        queued or running jobs (0: no limit), BudgetExceeded when their work and this one's
        would pass max_work (0: no limit), and WorkspaceGone when an upload the
        spec uses (its workspace, an obstacle's file) no longer exists; the job holds its
        uploads until it ends."""
        jid = uuid.uuid4().hex
        now = time.time()
        problem = spec.get("problem", {})
        wid = problem.get("workspace", {}).get("id")
        # every upload the job reads: its workspace and its obstacles' files
        uploads = list(
            dict.fromkeys(
                u for u in [wid, *(o.get("id") for o in problem.get("obstacles") or [])] if u
            )
        )
        idem = f"{P}idem:{owner}:{idempotency_key}" if idempotency_key else ""
        mapping = {
            "id": jid,
            "owner": owner,
            "state": "queued",
            "spec": _j(spec),
            "created_at": repr(now),
            "updated_at": repr(now),
            "generation": "0",
            "evaluations_done": "0",
            "evaluations_total": str(total),
            "info": _j(info or {}),
            "workspace": wid or "",
            "uploads": _j(uploads),
            "idem": idem,
        }
        # a client that gives up after `timeout` was told nothing was created: a script that
        # only runs later (Redis was paused) creates nothing either
        deadline = now + self.timeout if self.timeout else 0
        args = {
            "mapping": mapping,
            "jid": jid,
            "now": now,
            "max_active": max_active,
            "idem": bool(idem),
            "uploads": uploads,
            "prefix": P,
            "deadline": deadline,
            "counted": counted,
            "work": int(work),
            "max_work": max_work,
        }
        keys = [
            f"{P}job:{jid}",
            f"{P}owner:{owner}:jobs",
            f"{P}jobs:all",
            f"{P}jobs:active",
            f"{P}owner:{owner}:active",
            idem or f"{P}idem:-",
            f"{P}owner:{owner}:work",
        ]
        kind, value = self._create(keys=keys, args=[_j(args)])
        kind = kind.decode()
        if kind == "quota":
            raise QuotaExceeded(int(value), max_active)
        if kind == "budget":
            raise BudgetExceeded(int(value), int(work), max_work)
        if kind == "late":
            raise redis.TimeoutError("Redis ran the job's creation after its deadline")
        if kind == "upload":
            gone = value.decode()
            what = "workspace id" if gone == wid else "uploaded file id"
            raise WorkspaceGone(f"{what} {gone!r} not found")
        return value.decode(), kind == "created"

    def delete_job(self, jid: str) -> None:
        """Remove a job that never started (its start could not be queued) and its holds, in
        one script of commands a full Redis still runs (deletions), so a job refused for lack
        of memory is not left behind; its uploads expire again if no live job uses them."""
        self._delete(keys=[f"{P}job:{jid}"], args=[P, jid, self.retention])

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
            "eval_max": float(d.get("eval_max", 0.0)),
            "info": json.loads(d.get("info", "{}")),
            "front_size": int(d["front_size"]) if d.get("front_size") else None,
        }
        return out

    def idempotent_job(self, owner: str, key: str) -> dict[str, Any] | None:
        """The job an owner created with this idempotency key, if it is still there."""
        jid = self.r.get(f"{P}idem:{owner}:{key}")
        return None if jid is None else self.job(jid.decode())

    def field(self, jid: str, name: str) -> str | None:
        """One field of a job's status hash, or None."""
        v = self.r.hget(f"{P}job:{jid}", name)
        return None if v is None else v.decode()

    def owner_work(self, owner: str) -> int:
        """The target evaluations the owner's queued and running jobs hold of its budget."""
        return sum(int(w) for w in self.r.hvals(f"{P}owner:{owner}:work"))

    def active_count(self, owner: str) -> int:
        """The owner's queued or running jobs that take a slot of its quota."""
        return int(self.r.scard(f"{P}owner:{owner}:active"))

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

    @staticmethod
    def _fields(fields: dict[str, Any]) -> dict[str, str]:
        enc = {k: (_j(v) if isinstance(v, dict | list) else str(v)) for k, v in fields.items()}
        enc["updated_at"] = repr(time.time())
        return enc

    def commit(
        self,
        jid: str,
        owner: str,
        guard: tuple[str, str],
        *,
        populations: dict[int, np.ndarray] | None = None,
        run: dict[str, Any] | None = None,
        fields: dict[str, Any] | None = None,
        events: Sequence[tuple[str, dict[str, Any]]] = (),
        messages: Sequence[tuple[int, list[int]]] = (),
        done: int = -1,
    ) -> bool:
        """One step of a running job, written atomically if the job is not final and its
        field guard[0] still holds guard[1]: generation designs, the Run state (without
        evaluations: those are the generations' results already, so a save does not grow
        with the run; the history apart, since snapshots read it alone), status fields,
        events and evaluation messages (generation, indices) queued for the broker. done:
        a generation now recorded, whose leases end."""
        sets: dict[str, str] = {}
        for g, X in (populations or {}).items():
            sets[f"{P}job:{jid}:pop:{g}"] = _j(np.asarray(X, dtype=float).tolist())
        if run is not None:
            sets[f"{P}job:{jid}:run"] = _j({k: v for k, v in run.items() if k != "evaluations"})
            sets[f"{P}job:{jid}:history"] = _j(run["history"])
        args = {
            "guard": list(guard),
            "set": sets,
            "hset": self._fields(fields or {}),
            "events": [[k, _j(d)] for k, d in events],
            "messages": [_j([g, list(ix)]) for g, ix in messages],
            "jid": jid,
            "owner": owner,
            "done": done,
        }
        keys = [
            f"{P}job:{jid}",
            f"{P}job:{jid}:events",
            f"{P}job:{jid}:pending",
            f"{P}sched:owners",
            f"{P}sched:owner:{owner}",
            f"{P}leases",
        ]
        return bool(self._commit(keys=keys, args=[_j(args)]))

    def transition(
        self,
        jid: str,
        events: Sequence[tuple[str, dict[str, Any]]] = (),
        result: dict[str, Any] | None = None,
        history: list[dict[str, Any]] | None = None,
        keep: bool = False,
        **fields: Any,
    ) -> bool:
        """End the job (fields hold its final state) unless it has ended already, in one
        atomic step with its events, result and final history; see _FINISH. keep: its run
        state and recorded generations stay (to expire) instead of being deleted. Returns
        whether it happened."""
        args = {
            "fields": self._fields(fields),
            "events": [[k, _j(d)] for k, d in events],
            "result": "" if result is None else _j(result),
            "history": "" if history is None else _j(history),
            "retention": self.retention,
            "prefix": P,
            "jid": jid,
            "now": time.time(),
            "keep": keep,
        }
        keys = [f"{P}job:{jid}", f"{P}job:{jid}:events", f"{P}job:{jid}:result"]
        return bool(self._finish(keys=keys, args=[_j(args)]))

    def cancel(self, jid: str) -> bool:
        """Cancel a queued or running job; False if it has already finished. Its run state
        and recorded generations stay for settle_cancelled (its best so far)."""
        events = [("state", {"state": "cancelled"})]
        return self.transition(jid, events, keep=True, state="cancelled", cancel_requested="1")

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

    def prune_expired(self, limit: int = 200) -> int:
        """Drop the index entries (owner lists, jobs:all) of finished jobs whose keys have
        expired; returns how many."""
        now = time.time()
        due = self.r.zrangebyscore(f"{P}jobs:expiry", "-inf", now, start=0, num=limit)
        pipe = self.r.pipeline(transaction=False)
        for member in due:
            owner, jid = json.loads(member)
            pipe.zrem(f"{P}owner:{owner}:jobs", jid)
            pipe.srem(f"{P}jobs:all", jid)
            pipe.zrem(f"{P}jobs:expiry", member)
        pipe.execute()
        return len(due)

    # ---------------------------------------------------------------- run state
    def history(self, jid: str) -> list[dict[str, Any]]:
        raw = self.r.get(f"{P}job:{jid}:history")
        return [] if raw is None else json.loads(raw)

    def load_run(self, jid: str, evaluations: bool = True, since: int = 0) -> dict[str, Any] | None:
        """The Run state saved last, with the results of its recorded generations (from
        generation `since` on) as its evaluations, in generation and index order, unless
        evaluations is False. A finished job has none (its run state is deleted with its
        per-generation records)."""
        raw = self.r.get(f"{P}job:{jid}:run")
        if raw is None:
            return None
        state = json.loads(raw)
        if evaluations:
            pipe = self.r.pipeline(transaction=False)
            for g in range(since, len(state["history"])):
                pipe.hgetall(f"{P}job:{jid}:res:{g}")
            state["evaluations"] = [
                json.loads(res[k]) for res in pipe.execute() for k in sorted(res, key=int)
            ]
        return state

    def population(self, jid: str, g: int) -> np.ndarray | None:
        raw = self.r.get(f"{P}job:{jid}:pop:{g}")
        return None if raw is None else np.array(json.loads(raw), dtype=float)

    def record_result(
        self, jid: str, g: int, i: int, record: dict[str, Any], bucket: str = ""
    ) -> tuple[bool, int]:
        """Store evaluation (g, i) once and mark progress. Returns (stored now, results
        recorded for g); one atomic script and one round trip, so exactly one writer sees
        the last result arrive and the counters (and the metrics field `bucket`, if given)
        count each evaluation once. Nothing is stored once the job has ended: (False, 0)."""
        seconds = repr(float(record.get("seconds", 0)))
        new, count = self._record(
            keys=[f"{P}job:{jid}", f"{P}job:{jid}:res:{g}", f"{P}metrics"],
            args=[str(i), _j(record), repr(time.time()), seconds, bucket],
        )
        return bool(new), int(count)

    def results(self, jid: str, g: int) -> dict[int, dict[str, Any]]:
        raw = self.r.hgetall(f"{P}job:{jid}:res:{g}")
        return {int(k): json.loads(v) for k, v in raw.items()}

    def recorded(self, jid: str, g: int) -> set[int]:
        return {int(k) for k in self.r.hkeys(f"{P}job:{jid}:res:{g}")}

    def result(self, jid: str) -> dict[str, Any] | None:
        raw = self.r.get(f"{P}job:{jid}:result")
        return None if raw is None else json.loads(raw)

    def amend_result(self, jid: str, extras: dict[str, Any]) -> bool:
        """Add extras to the job's stored result: ``fingerprint`` at the top, the rest into
        ``best``; only while the result exists, keeping its time to live. Whether it did."""
        key = f"{P}job:{jid}:result"
        result = self.result(jid)
        if result is None or result.get("best") is None:
            return False
        extras = dict(extras)
        if "fingerprint" in extras:
            result["fingerprint"] = extras.pop("fingerprint")
        result["best"].update(extras)
        return bool(self.r.set(key, _j(result), xx=True, keepttl=True))

    # ---------------------------------------------------------------- messages and leases
    def pending(self, jid: str) -> list[tuple[int, list[int]]]:
        """The job's messages waiting for their turn at the broker: (generation, indices)."""
        return [tuple(json.loads(m)) for m in self.r.lrange(f"{P}job:{jid}:pending", 0, -1)]

    def release(self, budget: int) -> list[tuple[str, str, int, list[int]]]:
        """Lease pending messages, owners and then jobs taking turns, until `budget` are
        leased: (message id, job, generation, indices) for the broker."""
        out = self._release(keys=[], args=[budget, repr(time.time()), P])
        msgs = []
        for mid, raw in zip(out[::2], out[1::2], strict=True):
            g, indices = json.loads(raw)
            msgs.append((mid.decode(), mid.decode().split(":")[0], int(g), list(indices)))
        return msgs

    def take(
        self,
        mid: str,
        jid: str,
        g: int,
        indices: list[int],
        holder: dict[str, Any],
        max_attempts: int,
    ) -> tuple[str, list[int], dict[str, Any]]:
        """A worker takes message mid: ('run', indices left to do, lease) with the lease now
        held by `holder` (worker, instance, pid) and one more attempt; ('skip', [], {}) if
        nothing is left to do or the job has ended; ('poison', left, lease) if the message
        was started max_attempts times already."""
        args = {
            "mid": mid,
            "jid": jid,
            "g": g,
            "indices": indices,
            "now": time.time(),
            "max_attempts": max_attempts,
            **holder,
        }
        keys = [f"{P}leases", f"{P}job:{jid}", f"{P}job:{jid}:res:{g}"]
        kind, todo, lease = self._take(keys=keys, args=[_j(args)])
        return kind.decode(), json.loads(todo), json.loads(lease)

    def leases(self) -> dict[str, dict[str, Any]]:
        return {k.decode(): json.loads(v) for k, v in self.r.hgetall(f"{P}leases").items()}

    def requeue_lease(self, mid: str, lease: dict[str, Any], error: str | None = None) -> None:
        """Mark a lease as handed to the broker again (now), keeping its attempts."""
        lease = {**lease, "state": QUEUED, "at": time.time()}
        if error is not None:
            lease["error"] = error
        self.r.hset(f"{P}leases", mid, _j(lease))

    def mark_unsent(self, mids: list[str]) -> int:
        """Mark the leases of messages the broker refused, those still queued, as unsent:
        the watchdog sends them again at its next pass. How many it marked."""
        return int(self._unsent(keys=[f"{P}leases"], args=list(mids)))

    def drop_lease(self, mid: str) -> None:
        self.r.hdel(f"{P}leases", mid)

    # ---------------------------------------------------------------- locks, progress marks
    def lock(self, name: str, ttl: float) -> str | None:
        token = uuid.uuid4().hex
        ok = self.r.set(f"{P}lock:{name}", token, nx=True, px=int(ttl * 1000))
        return token if ok else None

    def unlock(self, name: str, token: str) -> None:
        self._unlock(keys=[f"{P}lock:{name}"], args=[token])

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
        return decode_events(raw)
