"""The event-driven generation loop against a real Redis, dispatch order scrambled.

A dispatcher here is a queue this test drains in a shuffled order, delivering every
evaluation twice: what Celery may do after redeliveries. The job must end exactly where the
in-process run of the same spec ends.
"""

import json
import random

import numpy as np
import pytest
import redis

from core.problems import builtin
from core.runner import LocalEvaluator, Run, run_local
from core.spec import ProblemSpec
from worker import engine
from worker.jobs import job_settings
from worker.store import JobStore

SPEC = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "algorithm": "eda",
    "population": 8,
    "generations": 3,
    "seed": 4,
    "mode": "fast",
}


class QueueDispatch:
    def __init__(self):
        self.queue: list[tuple] = []

    def evaluations(self, jid, g, indices):
        self.queue += [("eval", jid, g, i) for i in indices]

    def start(self, jid):
        self.queue.append(("start", jid))


def drain(store, dispatch, rng, duplicate=True):
    while dispatch.queue:
        rng.shuffle(dispatch.queue)
        task = dispatch.queue.pop()
        if task[0] == "start":
            engine.start(store, task[1], dispatch)
        else:
            engine.evaluate(store, *task[1:], dispatch)
            if duplicate:
                engine.evaluate(store, *task[1:], dispatch)


@pytest.fixture()
def store(redis_server):
    s = JobStore(redis.Redis.from_url(redis_server.url))
    s.r.flushdb()
    return s


def in_process():
    p = builtin("mobile_platform")
    settings = job_settings(SPEC)
    with LocalEvaluator(p, settings.mode, workers=1) as ev:
        return run_local(Run(p, settings), ev)


def strip(history):
    return [{k: v for k, v in h.items() if k != "eval_seconds"} for h in history]


def test_service_loop_equals_in_process_run(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    d.start(jid)
    drain(store, d, random.Random(0))
    job = store.job(jid)
    assert job["state"] == "succeeded"
    assert job["evaluations_done"] == 24  # duplicates were not counted
    ref = in_process().to_state()
    got = store.load_run(jid)
    assert strip(got["history"]) == strip(ref["history"])
    assert [{k: v for k, v in e.items() if k != "seconds"} for e in got["evaluations"]] == [
        {k: v for k, v in e.items() if k != "seconds"} for e in ref["evaluations"]
    ]
    result = store.result(jid)
    assert result["best"]["x"] == job["best"]["x"]
    assert len(result["best"]["reached"]) == 1758
    kinds = [k for _, k, _ in store.events(jid)]
    assert kinds == ["state"] + ["generation"] * 3 + ["state"]
    assert [d["generation"] for _, k, d in store.events(jid) if k == "generation"] == [0, 1, 2]


def test_watchdog_redispatches_lost_evaluations_and_finishes(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d)
    lost = [t for t in d.queue if t[3] in (2, 5)]  # two messages vanish with a dead worker
    d.queue = [t for t in d.queue if t not in lost]
    drain(store, d, random.Random(1), duplicate=False)
    assert store.job(jid)["state"] == "running" and len(store.results(jid, 0)) == 6
    assert engine.sweep(store, d, stall_seconds=3600) == []  # not stalled yet: nothing
    did = engine.sweep(store, d, stall_seconds=0.0)
    assert did == [f"{jid}: redispatch 0 x2"]
    drain(store, d, random.Random(2))
    assert store.job(jid)["state"] == "succeeded"
    assert strip(store.load_run(jid)["history"]) == strip(in_process().to_state()["history"])


def test_watchdog_finishes_a_generation_whose_finaliser_died(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d)
    for _, j, g, i in list(d.queue):  # record all results without finalising
        rec = engine.evaluate_design(builtin("mobile_platform"), g, i,
                                     store.population(j, g)[i], "fast")  # fmt: skip
        store.record_result(j, g, i, json.loads(json.dumps(rec.__dict__)))
    d.queue.clear()
    assert engine.sweep(store, d, stall_seconds=3600) == [f"{jid}: finalize 0"]
    assert len(d.queue) == 8 and store.load_run(jid)["history"][0]["generation"] == 0


def test_cancel_stops_the_next_generation(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3)
    d = QueueDispatch()
    engine.start(store, jid, d)
    assert store.cancel(jid)
    drain(store, d, random.Random(3))
    assert store.results(jid, 0) == {} and store.population(jid, 1) is None
    assert engine.sweep(store, d, stall_seconds=0.0) == []


def test_a_job_that_cannot_run_fails_with_its_reason(store):
    torque = ProblemSpec.builtin("spot_welding").model_dump(mode="json", exclude_none=True)
    bad = dict(SPEC, algorithm="eda-select", problem=torque)
    jid, _ = store.create_job("alice", bad, total=8 * 3)
    engine.start(store, jid, QueueDispatch())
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


def test_messages_cover_every_index_once():
    from worker.tasks import chunks

    parts = chunks(list(range(100)), 2)
    assert [len(c) for c in parts] == [13] * 7 + [9]
    assert [i for c in parts for i in c] == list(range(100))
    assert chunks([7], 0) == [[7]] and chunks([], 3) == []
