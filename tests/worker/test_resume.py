"""A cancelled run's best so far and resuming a run, in the worker, against a real Redis.

A cancelled run keeps a result: its best design so far, certified as a finished run's best
(the design evaluated afresh: mask, certificates, poses, sensitivity, fingerprint). A resumed
job continues the saved run; resumed after a cancel it ends exactly where the uninterrupted
run ends, and a succeeded run resumed with more generations ends where a run of that many
generations ends.
"""

import json
import random

import numpy as np
import pytest
from engine_loop import QueueDispatch, deliver, drain

from core.handoff.poses import pose_rows
from core.handoff.sensitivity import sensitivity
from core.problem.builtins import builtin
from core.run import LocalEvaluator, Run, run_local
from core.run.study import fingerprint
from core.spec import ProblemSpec
from worker import engine
from worker.jobs import job_settings
from worker.store import P

SPEC = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "algorithm": "eda",
    "population": 8,
    "generations": 3,
    "seed": 7,
    "mode": "fast",
}
INFO = {"kind": "run"}


def in_process(generations):
    p = builtin("mobile_platform")
    settings = job_settings({**SPEC, "generations": generations})
    with LocalEvaluator(p, settings.mode, workers=1) as ev:
        return run_local(Run(p, settings), ev)


def strip(history):
    return [{k: v for k, v in h.items() if k != "eval_seconds"} for h in history]


def until_recorded(store, d, jid, generations, rng):
    """Deliver messages until the job has recorded that many generations."""
    while store.job(jid)["generation"] < generations:
        rng.shuffle(d.queue)
        deliver(store, d, d.queue.pop())


def run_keys(store, jid):
    base = f"{P}job:{jid}"
    return sorted(
        k.decode()
        for k in store.r.scan_iter(f"{base}:*")
        if k.decode().split(":")[3] in ("run", "pop", "res")
    )


def test_a_cancelled_run_keeps_its_certified_best_so_far(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3, info=INFO)
    d = QueueDispatch()
    d.start(jid)
    until_recorded(store, d, jid, 2, random.Random(0))
    assert store.cancel(jid)
    # until a worker certifies it, the run's state and records stay (expiring with the job)
    assert store.unsettled(jid) and store.result(jid) is None
    assert 0 < store.r.ttl(f"{P}job:{jid}:run") <= 3600
    drain(store, d, random.Random(1))  # the messages in flight count for nothing
    assert engine.settle_cancelled(store, jid)
    assert not engine.settle_cancelled(store, jid)  # once
    assert run_keys(store, jid) == [] and not store.unsettled(jid)

    ref = in_process(2)
    best = ref.best_so_far()
    result = store.result(jid)
    assert result["generations_done"] == 2 and result["evaluations_done"] == 16
    assert result["settings"]["generations"] == 3
    assert strip(result["history"]) == strip(ref.to_state()["history"])
    assert result["best"]["x"] == best.x and result["best"]["objective"] == best.objective
    # certified as any best: the mask of the design evaluated afresh, each reached target
    # with its pose, and the report's extras
    fresh = ref.problem.evaluate(np.asarray(best.x), mode="fast")
    assert result["best"]["reached"] == fresh.reached.astype(int).tolist()
    assert result["best"]["poses"] == json.loads(json.dumps(pose_rows(ref.problem, fresh)))
    assert sum(row[4] for row in result["best"]["poses"]["rows"]) == fresh.reached.sum() > 0
    assert result["fingerprint"] == fingerprint(ref.problem, "fast")
    table = sensitivity(ref.problem, best.x, "fast")
    assert result["best"]["sensitivity"] == json.loads(json.dumps(table))
    # the result and the saved run live as long as the job
    expires = store.r.pexpiretime(f"{P}job:{jid}")
    for suffix in ("result", "saved"):
        assert store.r.pexpiretime(f"{P}job:{jid}:{suffix}") == expires > 0
    assert len(store.saved_run(jid)["evaluations"]) == 16


def test_a_resumed_cancelled_run_ends_where_the_uninterrupted_run_ends(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3, info=INFO)
    d = QueueDispatch()
    d.start(jid)
    until_recorded(store, d, jid, 1, random.Random(2))
    assert store.cancel(jid)
    drain(store, d, random.Random(3))
    assert engine.settle_cancelled(store, jid)

    again, _ = store.create_job("alice", SPEC, total=8 * 3, info={**INFO, "resumed_from": jid})
    d.start(again)
    drain(store, d, random.Random(4))
    job = store.job(again)
    assert job["state"] == "succeeded", job
    assert job["evaluations_done"] == 24  # the 8 it took over and the 16 it ran
    ref = in_process(3)
    result = store.result(again)
    assert strip(result["history"]) == strip(ref.to_state()["history"])
    assert result["best"]["x"] == ref.best_so_far().x == job["best"]["x"]
    assert result["evaluations_done"] == 24
    # its stream tells the whole run: the generation it took over, then its own
    kinds = [(k, d.get("generation")) for _, k, d in store.events(again)]
    assert kinds == [("generation", 0), ("state", 1), ("generation", 1), ("generation", 2),
                     ("state", None)]  # fmt: skip
    assert run_keys(store, again) == []


def test_a_succeeded_run_runs_longer_to_the_longer_runs_result(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3, info=INFO)
    d = QueueDispatch()
    d.start(jid)
    drain(store, d, random.Random(5), duplicate=False)
    assert store.state(jid) == "succeeded"
    longer = {**SPEC, "generations": 5}
    again, _ = store.create_job("alice", longer, total=8 * 5, info={**INFO, "resumed_from": jid})
    d.start(again)
    drain(store, d, random.Random(6))
    ref = in_process(5)
    result = store.result(again)
    assert store.state(again) == "succeeded"
    assert strip(result["history"]) == strip(ref.to_state()["history"])
    assert result["best"]["x"] == ref.best_so_far().x
    assert result["generations_done"] == 5 and result["evaluations_done"] == 40


def test_a_resume_whose_saved_run_has_expired_fails_saying_so(store):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3, info=INFO)
    d = QueueDispatch()
    d.start(jid)
    drain(store, d, random.Random(7), duplicate=False)
    store.r.delete(f"{P}job:{jid}:saved")
    again, _ = store.create_job("alice", SPEC, total=8 * 3, info={**INFO, "resumed_from": jid})
    engine.start(store, again, d, engine.ServiceSettings())
    job = store.job(again)
    assert job["state"] == "failed"
    assert job["error"] == (
        f"ValueError: the saved state of job {jid}, which this job resumes, has expired"
    )


@pytest.mark.parametrize("recorded", [False, True])
def test_a_run_cancelled_in_its_first_generation_has_no_best_so_far(store, recorded):
    jid, _ = store.create_job("alice", SPEC, total=8 * 3, info=INFO)
    d = QueueDispatch()
    engine.start(store, jid, d, engine.ServiceSettings())
    if recorded:  # some of generation 0's results are in, not all
        deliver(store, d, d.queue.pop(0))
    assert store.cancel(jid) and store.unsettled(jid)
    assert engine.settle_cancelled(store, jid)
    assert store.result(jid) is None and store.saved_run(jid) is None
    assert run_keys(store, jid) == []
