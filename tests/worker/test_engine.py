"""The event-driven generation loop against a real Redis, dispatch order scrambled.

A dispatcher here is a queue this test drains in a shuffled order, delivering every message
twice: what Celery may do after redeliveries. Workers that die are leases taken and never
finished. The job must end exactly where the in-process run of the same spec ends.
"""

import json
import random
import re

import numpy as np
import pytest
import redis
from engine_loop import ALIVE, SETTINGS, QueueDispatch, deliver, drain

from core.handoff.sensitivity import sensitivity
from core.problem.builtins import builtin
from core.run import LocalEvaluator, Run, run_local
from core.run.study import fingerprint
from core.spec import ProblemSpec
from worker import engine, watchdog
from worker.errors import QuotaExceeded, WorkspaceGone
from worker.jobs import job_settings
from worker.settings import Settings
from worker.store import P

SPEC = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "algorithm": "eda",
    "population": 8,
    "generations": 3,
    "seed": 4,
    "mode": "fast",
}


def in_process():
    p = builtin("mobile_platform")
    settings = job_settings(SPEC)
    with LocalEvaluator(p, settings.mode, workers=1) as ev:
        return run_local(Run(p, settings), ev)


def strip(history):
    return [{k: v for k, v in h.items() if k != "eval_seconds"} for h in history]


def assert_equals_in_process(store, jid):
    job = store.job(jid)
    assert job["state"] == "succeeded", job
    assert job["evaluations_done"] == 24  # duplicates were not counted
    ref = in_process()
    result = store.result(jid)
    assert result["evaluations_done"] == 24  # the last Run held each evaluation once
    assert strip(result["history"]) == strip(store.history(jid))
    assert strip(result["history"]) == strip(ref.to_state()["history"])
    # the wall time counts each generation's, as in-process (it was 0 over the service)
    took = sum(h["eval_seconds"] for h in result["history"])
    assert result["wall_seconds"] == pytest.approx(took) and took > 0
    best = ref.best_so_far()
    assert result["best"]["x"] == best.x == job["best"]["x"]
    assert len(result["best"]["reached"]) == 1758
    # the report's extras, added after the finalise lock, equal the in-process report's
    assert result["fingerprint"] == fingerprint(ref.problem, ref.settings.mode)
    assert result["best"]["sensitivity"] == json.loads(
        json.dumps(sensitivity(ref.problem, best.x, ref.settings.mode))
    )


def test_service_loop_equals_in_process_run(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    d.start(jid)
    drain(store, d, random.Random(0))
    assert_equals_in_process(store, jid)
    kinds = [k for _, k, _ in store.events(jid)]
    assert kinds == ["state"] + ["generation"] * 3 + ["state"]
    assert [d["generation"] for _, k, d in store.events(jid) if k == "generation"] == [0, 1, 2]


def test_report_extras_never_bring_back_an_expired_result(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    d.start(jid)
    drain(store, d, random.Random(1), duplicate=False)
    key = f"{P}job:{jid}:result"
    assert store.amend_result(jid, {"fingerprint": "f" * 16, "note": 1})
    result = store.result(jid)
    assert result["fingerprint"] == "f" * 16 and result["best"]["note"] == 1
    assert 3590 < store.r.ttl(key) <= 3600  # its time to live is kept
    store.r.delete(key)
    assert not store.amend_result(jid, {"fingerprint": "0" * 16})
    assert not engine.report_extras(store, jid) and not store.r.exists(key)


def test_a_finished_job_keeps_its_status_history_events_and_result_for_the_retention(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    d.start(jid)
    drain(store, d, random.Random(5), duplicate=False)
    keys = sorted(k.decode() for k in store.r.scan_iter(f"{P}job:{jid}*"))
    base = f"{P}job:{jid}"
    # and its whole run state, saved for a run longer
    saved = f"{base}:saved"
    assert keys == [base, f"{base}:events", f"{base}:history", f"{base}:result", saved]
    assert all(3590 < store.r.ttl(k) <= 3600 for k in keys)
    assert store.leases() == {} and store.r.llen(f"{P}sched:owners") == 0
    assert store.active_jobs() == [] and store.r.scard(f"{P}owner:alice:active") == 0
    # once the keys have expired, the indexes drop the job too
    store.r.zadd(f"{P}jobs:expiry", {f'["alice", "{jid}"]': 1.0})
    for k in keys:
        store.r.delete(k)
    assert store.prune_expired() == 1
    assert store.list_jobs("alice") == [] and store.r.scard(f"{P}jobs:all") == 0


def test_messages_are_handed_out_a_few_per_worker_process(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    # 2 processes: 8 messages of one design, 2 x 2 handed to the broker, the rest waiting
    assert [(t[3], t[4]) for t in d.queue] == [(0, [0]), (0, [1]), (0, [2]), (0, [3])]
    assert [ix for _, ix in store.pending(jid)] == [[4], [5], [6], [7]]
    assert sorted(store.leases()) == [f"{jid}:0:{i}" for i in range(4)]
    deliver(store, d, d.queue.pop(0))  # one finishes: the next one is handed out
    assert [t[4] for t in d.queue] == [[1], [2], [3], [4]]


def test_owners_then_their_jobs_take_turns(store):
    a = [store.create_job("alice", SPEC, total=24)[0] for _ in range(3)]
    b = store.create_job("bob", SPEC, total=24)[0]
    d = QueueDispatch()
    for jid in [*a, b]:
        engine.start(store, jid, d, Settings(dispatch_slack=1))  # budget 2: a0 takes it all
    d.queue.clear()
    got = [(m[1], m[3][0]) for m in store.release(budget=14)]
    owners = ["alice" if jid in a else "bob" for jid, _ in got]
    assert owners == ["bob", "alice"] * 6  # bob had nothing waiting: he goes first
    assert [jid for jid, _ in got if jid in a] == [*a, *a]
    assert [i for jid, i in got if jid == b] == [0, 1, 2, 3, 4, 5]


def started_with_a_message_out(store):
    """(job id, dispatch, task) of a job started on the queue dispatch, with the first of its
    messages taken off the queue (as the broker hands it to a worker)."""
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    return jid, d, d.queue.pop(0)


def test_a_message_whose_worker_died_is_sent_again_at_once(store):
    jid, d, task = started_with_a_message_out(store)
    dead = {"worker": "gone@test", "instance": "i-dead", "pid": 2}
    assert store.take(*task[1:], dead, 3)[0] == "run"  # ... and its worker is SIGKILLed
    drain(store, d, random.Random(1), duplicate=False)
    assert store.job(jid)["state"] == "running" and store.job(jid)["generation"] == 0
    assert watchdog.sweep(store, d, SETTINGS) == [f"{task[1]}: sent again, its worker gone@test "
                                                "is gone"]  # fmt: skip
    drain(store, d, random.Random(2))
    assert_equals_in_process(store, jid)


def test_a_worker_restarted_under_its_name_does_not_keep_its_old_leases(store):
    _, d, task = started_with_a_message_out(store)
    store.take(*task[1:], ALIVE, 3)
    store.heartbeat("w@test", 60, "i-restarted", concurrency=2)
    assert watchdog.sweep(store, d, SETTINGS)[0].endswith("its worker w@test is gone")


def test_a_stalled_message_is_sent_again_after_a_multiple_of_its_evaluation_time(store):
    jid, d, task = started_with_a_message_out(store)
    store.take(*task[1:], ALIVE, 3)
    drain(store, d, random.Random(3), duplicate=False)  # 7 of 8 recorded; the 8th hangs
    job = store.job(jid)
    assert 0 < job["eval_max"] < 5
    assert watchdog.stall_limit(job, 1, SETTINGS) == SETTINGS.stall_floor  # 30 s
    assert watchdog.stall_limit(job, 1, Settings(stall_floor=0.0)) == pytest.approx(
        10 * job["eval_max"]
    )
    assert watchdog.sweep(store, d, SETTINGS) == []  # alive and within its limit
    quick = Settings(stall_floor=0.0, stall_factor=1e-6)
    (line,) = watchdog.sweep(store, d, quick)
    assert re.fullmatch(rf"{task[1]}: sent again, running for \d+ s \(limit 0 s\)", line)
    drain(store, d, random.Random(4))
    assert_equals_in_process(store, jid)


def test_a_message_that_keeps_killing_its_worker_fails_the_job(store):
    jid, d, task = started_with_a_message_out(store)
    for n in range(3):  # three workers die on it
        holder = {"worker": f"w{n}@test", "instance": f"i{n}", "pid": 10 + n}
        assert store.take(*task[1:], holder, 3)[0] == "run"
    engine.run_message(store, *task[1:], d, ALIVE, SETTINGS)
    job = store.job(jid)
    error = ("generation 0, design 0: the worker process evaluating it was lost in each of 3 "
             "attempts (the last on w2@test); it is not tried again")  # fmt: skip
    assert job["state"] == "failed" and job["error"] == error
    assert store.events(jid)[-1][1:] == ("state", {"state": "failed", "error": error})
    drain(store, d, random.Random(5))  # the rest of the job's messages do nothing
    assert store.job(jid)["evaluations_done"] == 0 and store.leases() == {}


def test_a_job_whose_evaluation_raises_fails_after_its_attempts(store):
    problem = builtin("mobile_platform")
    wid = store.put_workspace("alice", problem.workspace)["id"]
    spec = {**SPEC, "problem": {**SPEC["problem"], "workspace": {"id": wid, "pitch": 3.0}}}
    jid, _ = store.create_job("alice", spec, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    # the upload is gone before any evaluation ran, in a fresh worker process
    store.r.delete(f"{P}ws:{wid}")
    engine._PROBLEMS.clear()
    drain(store, d, random.Random(6), duplicate=False)
    job = store.job(jid)
    assert job["state"] == "failed"
    assert re.fullmatch(rf"generation 0, design \d: ValueError: workspace id {wid!r} not found "
                        r"\(in each of 3 attempts\)", job["error"])  # fmt: skip
    assert store.events(jid)[-1][1:] == ("state", {"state": "failed", "error": job["error"]})
    assert store.leases() == {} and store.pending(jid) == []


def test_evaluations_no_message_covers_are_queued_again(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    # Redis came back without its last writes: no message, lease or pending work is left
    d.queue.clear()
    store.r.delete(f"{P}leases", f"{P}job:{jid}:pending")
    assert watchdog.sweep(store, d, SETTINGS) == [f"{jid}: 8 evaluations of generation 0 queued "
                                                "again"]  # fmt: skip
    assert watchdog.sweep(store, d, SETTINGS) == []  # now they are covered
    drain(store, d, random.Random(7))
    assert_equals_in_process(store, jid)


def test_watchdog_finishes_a_generation_whose_finaliser_died(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    problem = builtin("mobile_platform")
    for i in range(8):  # record all results without finalising
        rec = engine.evaluate_design(problem, 0, i, store.population(jid, 0)[i], "fast")
        store.record_result(jid, 0, i, rec.__dict__)
    d.queue.clear()
    assert watchdog.sweep(store, d, SETTINGS) == [f"{jid}: finalize 0"]
    assert store.job(jid)["generation"] == 1 and len(d.queue) == 4
    assert {ls["g"] for ls in store.leases().values()} == {1}  # generation 0's are dropped


def test_cancel_stops_the_job_and_frees_its_messages(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    assert store.cancel(jid)
    assert store.leases() == {} and store.pending(jid) == []
    drain(store, d, random.Random(3))
    assert store.job(jid)["evaluations_done"] == 0 and store.population(jid, 1) is None
    assert store.r.exists(f"{P}job:{jid}:res:0") == 0
    assert watchdog.sweep(store, d, SETTINGS) == []
    # nothing was recorded: settling it leaves no best so far and no run state behind
    assert engine.settle_cancelled(store, jid) and store.result(jid) is None
    left = sorted(k.decode() for k in store.r.scan_iter(f"{P}job:{jid}:*"))
    assert left == [f"{P}job:{jid}:events", f"{P}job:{jid}:history"]


def test_a_job_that_cannot_run_fails_with_its_reason(store):
    torque = ProblemSpec.builtin("spot_welding").model_dump(mode="json", exclude_none=True)
    bad = dict(SPEC, algorithm="eda-select", problem=torque)
    jid, _ = store.create_job("alice", bad, total=8 * 3)
    engine.start(store, jid, QueueDispatch(), SETTINGS)
    job = store.job(jid)
    assert job["state"] == "failed" and "select generation needs a cheap objective" in job["error"]
    assert np.isfinite(job["created_at"])


def test_final_states_do_not_overwrite_each_other(store):
    a, _ = store.create_job("alice", SPEC, total=1)
    assert store.cancel(a) and store.state(a) == "cancelled"
    assert not store.transition(a, state="succeeded")
    assert store.state(a) == "cancelled" and a not in store.active_jobs()
    # the winner's event is written with its state; the loser writes none
    assert [(k, d) for _, k, d in store.events(a)] == [("state", {"state": "cancelled"})]
    b, _ = store.create_job("alice", SPEC, total=1)
    assert store.transition(b, state="succeeded")
    assert not store.cancel(b) and store.state(b) == "succeeded"
    assert store.events(b) == []


def test_an_owner_may_have_a_limited_number_of_live_jobs(store):
    a, _ = store.create_job("alice", SPEC, total=1, max_active=2)
    store.create_job("alice", SPEC, total=1, max_active=2, idempotency_key="k")
    with pytest.raises(QuotaExceeded, match="2 of your jobs are queued or running and the "
                       "limit is 2; submit again when one has finished"):  # fmt: skip
        store.create_job("alice", SPEC, total=1, max_active=2)
    assert store.create_job("bob", SPEC, total=1, max_active=2)[1]  # others are not held up
    again = store.create_job("alice", SPEC, total=1, max_active=2, idempotency_key="k")
    assert again[1] is False  # a retry of an accepted job is not a new job
    store.cancel(a)
    assert store.create_job("alice", SPEC, total=1, max_active=2)[1]
    assert len(store.list_jobs("alice")) == 3


def test_an_upload_expires_after_the_last_live_job_using_it(store):
    wid = store.put_workspace("alice", builtin("mobile_platform").workspace)["id"]
    assert 3590 < store.r.ttl(f"{P}ws:{wid}") <= 3600
    spec = {**SPEC, "problem": {**SPEC["problem"], "workspace": {"id": wid, "pitch": 3.0}}}
    a, _ = store.create_job("alice", spec, total=1)
    b, _ = store.create_job("alice", spec, total=1)
    assert store.r.ttl(f"{P}ws:{wid}") == -1  # kept while a job uses it
    store.cancel(a)
    assert store.r.ttl(f"{P}ws:{wid}") == -1
    store.cancel(b)
    assert 3590 < store.r.ttl(f"{P}ws:{wid}") <= 3600


def test_a_job_holds_its_obstacle_uploads_too(store):
    ws = builtin("mobile_platform").workspace
    wid, oid = (store.put_workspace("alice", ws)["id"] for _ in range(2))
    problem = {**SPEC["problem"], "workspace": {"id": wid, "pitch": 3.0}}
    with_obstacle = {**SPEC, "problem": {**problem, "obstacles": [{"id": oid}, {"id": oid}]}}
    missing = {**SPEC, "problem": {**problem, "obstacles": [{"id": "0" * 32}]}}
    with pytest.raises(WorkspaceGone, match=f"^uploaded file id '{'0' * 32}' not found$"):
        store.create_job("alice", missing, total=1)
    assert store.list_jobs("alice") == [] and store.r.ttl(f"{P}ws:{wid}") > 0
    a, _ = store.create_job("alice", with_obstacle, total=1)
    b, _ = store.create_job("alice", {**SPEC, "problem": {**SPEC["problem"], "obstacles": [
        {"id": oid}]}}, total=1)  # fmt: skip
    assert store.r.ttl(f"{P}ws:{wid}") == store.r.ttl(f"{P}ws:{oid}") == -1
    store.cancel(a)
    assert 3590 < store.r.ttl(f"{P}ws:{wid}") <= 3600 and store.r.ttl(f"{P}ws:{oid}") == -1
    store.cancel(b)
    assert 3590 < store.r.ttl(f"{P}ws:{oid}") <= 3600
    assert not store.r.exists(f"{P}ws:{wid}:jobs", f"{P}ws:{oid}:jobs")


def test_a_job_taken_back_leaves_nothing_even_when_redis_is_full(store):
    """What the API does when the job's start message is refused: the job, its index
    entries, idempotency key and hold on the upload go, in deletions a full Redis runs."""
    wid = store.put_workspace("alice", builtin("mobile_platform").workspace)["id"]
    spec = {**SPEC, "problem": {**SPEC["problem"], "workspace": {"id": wid, "pitch": 3.0}}}
    before = {k for k in store.r.scan_iter(f"{P}*") if not k.startswith(f"{P}ws:".encode())}
    jid, _ = store.create_job("alice", spec, total=1, idempotency_key="k1")
    assert store.r.ttl(f"{P}ws:{wid}") == -1
    store.r.config_set("maxmemory", 1)  # every denyoom write is refused from here
    try:
        with pytest.raises(redis.OutOfMemoryError):
            store.create_job("alice", spec, total=1)
        store.delete_job(jid)
    finally:
        store.r.config_set("maxmemory", 0)
    after = {k for k in store.r.scan_iter(f"{P}*") if not k.startswith(f"{P}ws:".encode())}
    assert after == before and store.list_jobs("alice") == []
    assert 3590 < store.r.ttl(f"{P}ws:{wid}") <= 3600  # no live job holds the upload
    assert store.create_job("alice", spec, total=1, idempotency_key="k1")[1]  # a new job


def test_messages_cover_every_index_once():
    parts = engine.chunks(list(range(100)), 2)
    assert [len(c) for c in parts] == [13] * 7 + [9]
    assert [i for c in parts for i in c] == list(range(100))
    assert engine.chunks([7], 0) == [[7]] and engine.chunks([], 3) == []


class RefusingDispatch(QueueDispatch):
    """A broker that refuses messages the way the Celery client reports a full Redis."""

    def __init__(self):
        super().__init__()
        self.refuse = True

    def send(self, messages):
        from kombu.exceptions import OperationalError

        if self.refuse:
            try:
                raise redis.OutOfMemoryError("command not allowed when used memory > 'maxmemory'")
            except redis.OutOfMemoryError as exc:
                raise OperationalError(str(exc)) from exc
        super().send(messages)


def test_a_broker_refusing_a_generations_messages_does_not_fail_the_job(store):
    """A full Redis refuses the next generation's messages after the generation committed
    (kombu wraps the error): the job stays running, the error propagates like Redis's own,
    the refused messages are marked unsent and the watchdog's next pass sends them again,
    without waiting for their stall limit; the run is the in-process run."""
    from kombu.exceptions import OperationalError

    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    problem = builtin("mobile_platform")
    for i in range(8):
        rec = engine.evaluate_design(problem, 0, i, store.population(jid, 0)[i], "fast")
        store.record_result(jid, 0, i, rec.__dict__)
    full = RefusingDispatch()
    with pytest.raises(OperationalError):
        engine.finalize(store, jid, 0, full, SETTINGS)
    job = store.job(jid)
    assert (job["state"], job["generation"]) == ("running", 1)
    leases = store.leases()
    # the budget (dispatch_slack 2 x 2 processes) leased 4 of the 8; those 4 were refused
    assert len(leases) == 4 and {v["state"] for v in leases.values()} == {"unsent"}
    with pytest.raises(OperationalError):  # still full: still unsent, nothing lost
        watchdog.sweep(store, full, SETTINGS)
    assert {v["state"] for v in store.leases().values()} == {"unsent"}
    full.refuse = False
    did = watchdog.sweep(store, full, SETTINGS)  # at once: SETTINGS' stall limit is 30 s
    assert len(did) == 4 and all(d.endswith(": sent again, the broker refused it") for d in did)
    assert {v["state"] for v in store.leases().values()} == {"queued"}
    assert len(full.queue) == 4, "the watchdog sent the refused messages again"
    drain(store, full, random.Random(1))
    assert_equals_in_process(store, jid)


def test_a_message_stops_at_the_design_during_which_its_job_was_cancelled(store, monkeypatch):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d, SETTINGS)
    evaluated = []
    real = engine.evaluate_design

    def cancelled_meanwhile(problem, g, i, x, mode):
        evaluated.append(i)
        if len(evaluated) == 2:
            assert store.cancel(jid)
        return real(problem, g, i, x, mode)

    monkeypatch.setattr(engine, "evaluate_design", cancelled_meanwhile)
    # one message of four designs: no store round trip before each, the record after the
    # second finds the job cancelled, and the last two are not evaluated
    assert engine.run_message(store, f"{jid}:0:big", jid, 0, [0, 1, 2, 3], d, ALIVE, SETTINGS) == 1
    assert evaluated == [0, 1] and store.recorded(jid, 0) == {0}
    assert store.job(jid)["state"] == "cancelled"
