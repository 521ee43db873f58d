"""Front jobs and range jobs in the worker, against a real Redis: a front job runs to the
in-process front, stops when cancelled, and is restarted by the watchdog when its process
was lost; a range job whose counts all failed fails, saying so."""

from __future__ import annotations

import time
from dataclasses import replace

from core.run.front import DEFAULT_FRONT_ALGORITHM, front_dict, front_state, run_front
from core.spec import ProblemSpec
from worker import counts, engine, front, jobs, watchdog
from worker.settings import Settings

SPEC = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "algorithm": "eda",
    "population": 8,
    "generations": 2,
    "seed": 5,
    "mode": "fast",
    "objectives": ["total_length", "reach"],
    "alpha": 80.0,
}
INFO = {"kind": "front", "objectives": ["total_length", "reach"], "alpha": 80.0}


class Starts:
    def __init__(self):
        self.started: list[str] = []

    def send(self, messages):
        raise AssertionError("a front job sends no evaluation messages")

    def start(self, jid):
        self.started.append(jid)


def problem_of(store):
    return lambda jid, spec: engine.job_problem(store, jid, spec)


def test_a_front_job_runs_to_the_in_process_front_once(store):
    jid, _ = store.create_job("alice", SPEC, total=16, info=INFO)
    front.run_front_job(store, jid, problem_of(store))
    job = store.job(jid)
    assert (job["state"], job["generation"], job["evaluations_done"]) == ("succeeded", 2, 16)
    problem = replace(ProblemSpec.model_validate(SPEC["problem"]).to_problem(), alpha=80.0)
    ref = front_dict(
        run_front(problem, SPEC["objectives"], population=8, generations=2, seed=5, workers=1)
    )
    res = store.result(jid)
    assert res["front"] == ref["front"] and job["front_size"] == len(ref["front"])
    # the service runs the in-process default, and says so
    assert res["algorithm"] == ref["algorithm"] == jobs.FRONT_ALGORITHM == DEFAULT_FRONT_ALGORITHM
    kinds = [(k, d.get("generation")) for _, k, d in store.events(jid)]
    assert kinds == [("state", 0), ("generation", 0), ("generation", 1), ("state", None)]
    front.run_front_job(store, jid, problem_of(store))  # a second delivery: nothing happens
    assert len(store.events(jid)) == 4


def test_a_cancelled_front_job_stops_at_its_next_generation(store):
    jid, _ = store.create_job("alice", {**SPEC, "generations": 5}, total=40, info=INFO)

    def cancelling(j, spec):
        store.cancel(j)  # as the API would, while the first generation runs
        return engine.job_problem(store, j, spec)

    front.run_front_job(store, jid, cancelling)
    job = store.job(jid)
    assert job["state"] == "cancelled" and store.result(jid) is None
    assert job["generation"] == 0  # not one generation recorded after the cancel


def test_the_watchdog_restarts_a_front_job_whose_process_was_lost(store):
    settings = Settings(stall_seconds=0.5)
    jid, _ = store.create_job("alice", SPEC, total=16, info=INFO)
    # a process took it (queued -> running) and died before its first generation ended
    lost = {"state": "running", "front_run": "lost", "progress_at": time.time()}
    store.commit(jid, "alice", ("state", "queued"), fields=lost)
    d = Starts()
    assert not any("restarted" in line for line in watchdog.sweep(store, d, settings))
    time.sleep(0.6)
    did = watchdog.sweep(store, d, settings)
    assert f"{jid}: front job restarted, no progress for 0.5 s" in did and d.started == [jid]
    assert store.job(jid)["state"] == "queued"
    front.run_front_job(store, jid, problem_of(store))  # the start sent again runs it whole
    assert store.job(jid)["state"] == "succeeded"


def test_a_range_job_whose_counts_all_failed_fails_saying_so(store):
    pid, _ = store.create_job(
        "alice",
        {"problem": {}},
        total=0,
        counted=False,
        info={"kind": "counts", "name": "r", "children": []},
    )
    assert counts.settle(store, pid) is False  # no counts yet (being created): not ended
    kids = []
    for n in (2, 3):
        cid, _ = store.create_job("alice", SPEC, total=16, info={"parent": pid, "joints": n})
        kids.append({"joints": n, "id": cid})
    store.update_job(pid, info={"kind": "counts", "name": "r", "children": kids})
    assert store.active_count("alice") == 2  # the counts, not the range job
    engine._fail(store, kids[0]["id"], "boom")
    assert store.job(pid)["state"] == "running"
    store.cancel(kids[1]["id"])
    assert counts.settle(store, pid) is True
    job = store.job(pid)
    assert job["state"] == "failed"
    assert job["error"] == "no joint count succeeded: 2 joints failed, 3 joints cancelled"


def _in_process_front(generations: int, **kw):
    problem = replace(ProblemSpec.model_validate(SPEC["problem"]).to_problem(), alpha=80.0)
    run = run_front(
        problem, SPEC["objectives"], population=8, generations=generations, seed=5, workers=1, **kw
    )
    return run


def test_a_lost_front_job_goes_on_from_its_last_saved_generation(store):
    """Its process saved generation 0 and was lost: the run sent again replays it and
    evaluates generations 1 and 2 only, to the front of one 3-generation run."""
    jid, _ = store.create_job("alice", {**SPEC, "generations": 3}, total=24, info=INFO)
    store.save_run(jid, front_state(_in_process_front(1)))
    front.run_front_job(store, jid, problem_of(store))
    assert store.job(jid)["state"] == "succeeded"
    gens = [d["generation"] for _, k, d in store.events(jid) if k == "generation"]
    assert gens == [1, 2]
    assert store.result(jid)["front"] == front_dict(_in_process_front(3))["front"]


def test_a_resumed_front_job_ends_with_the_uninterrupted_front(store):
    first, _ = store.create_job("alice", SPEC, total=16, info=INFO)
    front.run_front_job(store, first, problem_of(store))
    info = {**INFO, "resumed_from": first}
    jid, _ = store.create_job("alice", {**SPEC, "generations": 4}, total=32, info=info)
    front.run_front_job(store, jid, problem_of(store))
    job = store.job(jid)
    assert (job["state"], job["generation"], job["evaluations_done"]) == ("succeeded", 4, 32)
    whole = front_dict(_in_process_front(4))
    res = store.result(jid)
    for d in (res, whole):
        d.pop("wall_seconds")
    assert res == whole
    # the saved run it resumes has expired: the job fails saying so
    store.r.delete(f"crd:job:{first}:saved")
    late, _ = store.create_job("alice", {**SPEC, "generations": 4}, total=32, info=info)
    front.run_front_job(store, late, problem_of(store))
    assert store.job(late)["state"] == "failed"
    assert store.job(late)["error"] == (
        f"ValueError: the saved state of job {first}, which this job resumes, has expired"
    )
