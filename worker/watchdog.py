"""The watchdog's pass (``sweep``), which every worker process runs in turn: messages whose
worker is gone or that stalled are sent again, generations whose results are all in are
finalised, lost evaluations queued again, jobs that never started started (docs/DEPLOY.md)."""

from __future__ import annotations

import time
from typing import Any

from worker import counts, front
from worker.engine import _POPULATIONS, Dispatch, _cached, _messages, finalize, release, send
from worker.jobs import job_kind
from worker.settings import Settings as ServiceSettings
from worker.states import FINAL
from worker.store import RUNNING, UNSENT, JobStore


def stall_limit(job: dict[str, Any], designs: int, settings: ServiceSettings) -> float:
    """Seconds after which a message of `designs` evaluations of this job that is still
    running or waiting counts as lost: a multiple of the job's longest evaluation so far."""
    if job["eval_max"] <= 0:
        return settings.stall_seconds
    limit = settings.stall_factor * job["eval_max"] * designs
    return min(settings.stall_seconds, max(settings.stall_floor, limit))


def sweep(
    store: JobStore, dispatch: Dispatch, settings: ServiceSettings, leases: bool = True
) -> list[str]:
    """One watchdog pass; returns what it did (for logs and tests).

    With leases, messages are sent again whose worker is gone (its heartbeat expired, or it
    restarted as a new process) or that ran or waited past the stall limit. Then for each
    active job: a generation whose results are all in is finalised, evaluations that no
    message covers (lost with a Redis that restarted without its last writes) are queued
    again, a queued job that never started is started. Finally waiting messages are handed
    to the broker and expired jobs leave the indexes.
    """
    did: list[str] = []
    now = time.time()
    jobs: dict[str, dict[str, Any] | None] = {}

    def job(jid: str) -> dict[str, Any] | None:
        if jid not in jobs:
            jobs[jid] = store.job(jid)
        return jobs[jid]

    if leases:
        live = store.live_workers()
        for mid, lease in store.leases().items():
            j = job(lease["jid"])
            if j is None or j["state"] in FINAL or lease["g"] < j["generation"]:
                store.drop_lease(mid)  # its job or generation is over
                continue
            age = now - lease["at"]
            limit = stall_limit(j, len(lease["indices"]), settings)
            if lease["state"] == RUNNING:
                w = live.get(lease.get("worker", ""))
                if w is None or w["instance"] != lease.get("instance"):
                    why = f"its worker {lease.get('worker')} is gone"
                elif age > limit:
                    why = f"running for {age:.0f} s (limit {limit:.0f} s)"
                else:
                    continue
            elif lease["state"] == UNSENT:
                why = "the broker refused it"
            elif age > limit:
                why = f"waiting for {age:.0f} s (limit {limit:.0f} s)"
            else:
                continue
            store.requeue_lease(mid, lease)
            send(store, dispatch, [(mid, lease["jid"], lease["g"], lease["indices"])])
            did.append(f"{mid}: sent again, {why}")
    for jid in store.active_jobs():
        j = job(jid)
        if j is None or j["state"] in FINAL:
            continue
        kind = job_kind(j["spec"], j["info"])
        if kind == "counts":  # runs nothing itself: follows its children
            if counts.settle(store, jid):
                did.append(f"{jid}: range job settled")
            continue
        if kind == "front" and front.restart_lost(store, j, settings):
            dispatch.start(jid)
            did.append(f"{jid}: front job restarted, no progress for {settings.stall_seconds:g} s")
            continue
        if j["state"] == "queued":
            if now - max(j["created_at"], store.progress_at(jid)) > settings.stall_floor:
                dispatch.start(jid)
                store.touch(jid)
                did.append(f"{jid}: start sent again")
            continue
        g = j["generation"]
        X = _cached(_POPULATIONS, (jid, g), lambda jid=jid, g=g: store.population(jid, g))
        if X is None:
            continue
        # read in this order, a message moving from pending to leased to recorded while we
        # read is seen at least once: nothing is queued twice by mistake
        waiting = {i for pg, ix in store.pending(jid) if pg == g for i in ix}
        leased = {
            i
            for ls in store.leases().values()
            if ls["jid"] == jid and ls["g"] == g
            for i in ls["indices"]
        }
        missing = set(range(len(X))) - store.recorded(jid, g)
        if not missing:
            # the process that recorded the last result is finalising (it holds the lock),
            # or it died doing so
            if finalize(store, jid, g, dispatch, settings, wait=0.0):
                did.append(f"{jid}: finalize {g}")
            continue
        lost = sorted(missing - waiting - leased)
        if lost and store.commit(
            jid, j["owner"], ("generation", str(g)), messages=_messages(store, g, lost)
        ):
            did.append(f"{jid}: {len(lost)} evaluations of generation {g} queued again")
    release(store, dispatch, settings)
    store.prune_expired()
    return did
