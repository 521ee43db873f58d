"""A joint-count range job: a parent job whose children are ordinary jobs, one per count,
each run and certified as any job is. The parent runs nothing itself; it follows its
children (``settle``) and, once every child has ended, holds the per-count summary
(core.run.counts.summary) as its result.

``settle`` is called whenever a child ends (by the worker that ended it, by the API that
cancelled it) and by the watchdog for every active parent, so a parent whose last child
ended while its settler died still ends. It is idempotent: each child's end is told once in
the parent's events (``count``), and the parent's end happens once (the store's finish).
"""

from __future__ import annotations

import json
from typing import Any

from core.run.counts import summary
from worker.states import FINAL
from worker.store import JobStore

SETTLE_LOCK_TTL = 10.0


def children(job: dict[str, Any]) -> dict[int, str]:
    """joint count -> child job id of a parent job."""
    return {int(c["joints"]): c["id"] for c in job["info"].get("children", [])}


def child_result_path(cid: str) -> str:
    """Where a client reads a count's result (the summary's `result` of that count)."""
    return f"/v1/jobs/{cid}/result"


def range_summary(store: JobStore, job: dict[str, Any]) -> dict[str, Any] | None:
    """The summary of a parent's succeeded children, as core.run.counts.summary gives it
    in-process, each count's `result` the URL of its child's result and `job` its id; None
    when no child has succeeded."""
    kids = children(job)
    results = {}
    for n, cid in kids.items():
        res = store.result(cid) if store.state(cid) == "succeeded" else None
        if res is not None:
            results[n] = res
    if not results:
        return None
    s = summary(job["info"]["name"], results)
    for row in s["by_joints"]:
        row["job"] = kids[row["joints"]]
        row["result"] = child_result_path(row["job"])
    if s["best"] is not None:
        s["best"]["job"] = kids[s["best"]["joints"]]
        s["best"]["result"] = child_result_path(s["best"]["job"])
    s["not_run"] = [
        {"joints": n, "job": cid, "state": store.state(cid)}
        for n, cid in sorted(kids.items())
        if n not in results
    ]
    return s


def settle(store: JobStore, pid: str) -> bool:
    """Bring parent pid up to date with its children: running once one runs, a `count`
    event per child that ended, and its end once all have (succeeded with the summary when
    some count succeeded, else failed). Whether the parent has ended."""
    token = store.lock(f"settle:{pid}", ttl=SETTLE_LOCK_TTL)
    if token is None:
        return False  # another process settles it now; the watchdog comes back
    try:
        job = store.job(pid)
        if job is None or job["state"] in FINAL:
            return job is not None
        kids = children(job)
        if not kids:  # its counts' jobs are being created: nothing to follow yet
            return False
        told = set(json.loads(store.field(pid, "told") or "[]"))
        states = {n: store.job(cid) for n, cid in kids.items()}
        events: list[tuple[str, dict[str, Any]]] = []
        for n, child in sorted(states.items()):
            state = "expired" if child is None else child["state"]
            if n in told or (child is not None and state not in FINAL):
                continue
            best = (child or {}).get("best") or None
            events.append(
                (
                    "count",
                    {
                        "joints": n,
                        "job": kids[n],
                        "state": state,
                        "best_objective": None if best is None else best["objective"],
                    },
                )
            )
            told.add(n)
        started = any(c is not None and c["state"] != "queued" for c in states.values())
        done = sum(c["evaluations_done"] for c in states.values() if c is not None)
        if len(told) < len(kids):
            fields: dict[str, Any] = {"told": sorted(told), "evaluations_done": done}
            if started and job["state"] == "queued":
                fields["state"] = "running"
                events.insert(0, ("state", {"state": "running"}))
            if events or fields.get("state"):
                store.commit(
                    pid, job["owner"], ("state", job["state"]), fields=fields, events=events
                )
            return False
        s = range_summary(store, job)
        if s is None:
            error = "no joint count succeeded: " + ", ".join(
                f"{n} joints {'expired' if c is None else c['state']}"
                for n, c in sorted(states.items())
            )
            events.append(("state", {"state": "failed", "error": error}))
            store.transition(
                pid, events, state="failed", error=error, told=sorted(told), evaluations_done=done
            )
        else:
            best = s["best"]
            events.append(("state", {"state": "succeeded"}))
            store.transition(
                pid,
                events,
                result=s,
                state="succeeded",
                told=sorted(told),
                evaluations_done=done,
                best={}
                if best is None
                else {k: best[k] for k in ("x", "objective", "reachability", "lengths")},
            )
        return True
    finally:
        store.unlock(f"settle:{pid}", token)
