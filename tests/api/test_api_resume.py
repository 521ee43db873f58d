"""A cancelled run's best so far and resume over HTTP: exact bodies and the messages queued.
No Celery worker runs here; the engine's steps are driven in this process against the same
real Redis, so each state the API answers in is reached for certain."""

import json
import random

from api_helpers import ALICE, BOB, JOB, QUEUE, submit
from engine_loop import QueueDispatch, deliver, drain

from worker import engine


def queued_tasks(store) -> list[str]:
    """The tasks sent, in the order sent (the broker pushes each at the list's head)."""
    return [json.loads(m)["headers"]["task"] for m in reversed(store.r.lrange(QUEUE, 0, -1))]


def run_to_generation(store, jid, generations, seed=0):
    """The job's steps, delivered here, until it has recorded that many generations."""
    d = QueueDispatch()
    d.start(jid)
    rng = random.Random(seed)
    while store.job(jid)["generation"] < generations or store.job(jid)["state"] == "queued":
        rng.shuffle(d.queue)
        deliver(store, d, d.queue.pop())
    return d


def test_a_cancelled_run_shows_its_best_so_far_once_a_worker_certified_it(client, store):
    jid = submit(client)["id"]
    d = run_to_generation(store, jid, 1)
    assert client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE).status_code == 202
    # the cancel asked a worker to certify the best so far; until then, come back
    assert queued_tasks(store) == ["crdesign.start_job", "crdesign.settle_cancelled"]
    r = client.get(f"/v1/jobs/{jid}/result", headers=ALICE)
    assert (r.status_code, r.json(), r.headers["retry-after"]) == (
        409,
        {"detail": "job is cancelled; its best so far is being certified: retry in a few seconds"},
        "2",
    )
    store.r.delete(f"crd:lock:settle-sent:{jid}")  # as 10 s later: a lost message is sent again
    client.get(f"/v1/jobs/{jid}/result", headers=ALICE)
    assert queued_tasks(store)[-2:] == ["crdesign.settle_cancelled"] * 2
    drain(store, d, random.Random(1))
    assert engine.settle_cancelled(store, jid)
    r = client.get(f"/v1/jobs/{jid}/result", headers=ALICE)
    assert r.status_code == 200
    result = r.json()
    assert result == store.result(jid)
    assert (result["generations_done"], result["settings"]["generations"]) == (1, 3)
    assert result["best"]["x"] == store.job(jid)["best"]["x"]
    assert client.get(f"/v1/jobs/{jid}/result", headers=BOB).status_code == 404


def test_resume_a_cancelled_run_and_run_a_succeeded_one_longer(client, store):
    jid = submit(client)["id"]
    d = run_to_generation(store, jid, 2)
    client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE)
    r = client.post(f"/v1/jobs/{jid}/resume", headers=ALICE)
    assert (r.status_code, r.json(), r.headers["retry-after"]) == (
        409,
        {"detail": "job is cancelled; its run is being saved: retry in a few seconds"},
        "2",
    )
    drain(store, d, random.Random(2))
    engine.settle_cancelled(store, jid)
    too_few = client.post(f"/v1/jobs/{jid}/resume", json={"generations": 2}, headers=ALICE)
    assert (too_few.status_code, too_few.json()) == (
        422,
        {"detail": "generations (2) must exceed the 2 this run has done"},
    )
    r = client.post(f"/v1/jobs/{jid}/resume", headers={**ALICE, "Idempotency-Key": "r1"})
    assert r.status_code == 202
    new = r.json()
    assert r.headers["location"] == f"/v1/jobs/{new['id']}"
    assert (new["state"], new["resumed_from"], new["generations"]) == ("queued", jid, 3)
    assert (new["population"], new["seed"], new["evaluations_total"]) == (10, 2, 30)
    assert store.job(new["id"])["spec"] == store.job(jid)["spec"]
    assert queued_tasks(store)[-1] == "crdesign.start_job"
    retry = client.post(f"/v1/jobs/{jid}/resume", headers={**ALICE, "Idempotency-Key": "r1"})
    assert (retry.status_code, retry.json()["id"]) == (202, new["id"])
    # the resumed job runs to the end, then runs longer
    d = QueueDispatch()
    d.start(new["id"])
    drain(store, d, random.Random(3))
    assert store.state(new["id"]) == "succeeded"
    no_total = client.post(f"/v1/jobs/{new['id']}/resume", headers=ALICE)
    assert (no_total.status_code, no_total.json()) == (
        422,
        {"detail": "give generations, the run's total: more than the 3 it has done"},
    )
    over = client.post(f"/v1/jobs/{new['id']}/resume", json={"generations": 10**6}, headers=ALICE)
    assert over.status_code == 422
    assert over.json()["detail"].startswith("generations (1000000) is over this service's limit")
    longer = client.post(f"/v1/jobs/{new['id']}/resume", json={"generations": 5}, headers=ALICE)
    assert longer.status_code == 202
    assert (longer.json()["generations"], longer.json()["resumed_from"]) == (5, new["id"])
    assert longer.json()["evaluations_total"] == 50


def test_what_cannot_be_resumed_is_refused_saying_why(client, store):
    jid = submit(client)["id"]
    r = client.post(f"/v1/jobs/{jid}/resume", headers=ALICE)
    assert (r.status_code, r.json()) == (
        409,
        {"detail": "job is queued; only a cancelled or succeeded run can be resumed"},
    )
    assert client.post(f"/v1/jobs/{jid}/resume", headers=BOB).status_code == 404
    bad = client.post(f"/v1/jobs/{jid}/resume", json={"generation": 4}, headers=ALICE)
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "generation"]
    # cancelled before it started: no best so far, and a resume starts it afresh
    client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE)
    r = client.get(f"/v1/jobs/{jid}/result", headers=ALICE)
    assert (r.status_code, r.json()) == (
        409,
        {
            "detail": "job is cancelled; it was cancelled before its first generation was "
            "recorded, so it has no best so far"
        },
    )
    fresh = client.post(f"/v1/jobs/{jid}/resume", headers=ALICE).json()
    assert fresh["resumed_from"] is None and fresh["generations"] == JOB["generations"]
    # a succeeded run whose saved run has expired
    d = run_to_generation(store, fresh["id"], 3)
    drain(store, d, random.Random(4))
    store.r.delete(f"crd:job:{fresh['id']}:saved")
    r = client.post(f"/v1/jobs/{fresh['id']}/resume", json={"generations": 4}, headers=ALICE)
    assert (r.status_code, r.json()) == (
        409,
        {
            "detail": f"the saved run of job {fresh['id']} has expired (runs are kept 30 days); "
            "submit the problem again"
        },
    )
