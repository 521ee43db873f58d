"""Compute budgets: a job's work is population x generations x targets; one job may ask for
max_job_work (else 422), one owner's queued and running jobs together for max_owner_work
(else 429 with Retry-After); a job gives its work back when it ends, however it ends."""

from api_helpers import ALICE, BOB, JOB, submit

TARGETS = 1758  # mobile_platform's
WORK = 10 * 3 * TARGETS  # JOB's


def test_one_job_may_not_ask_for_more_than_the_per_job_budget(make_client, store):
    client = make_client(max_job_work=WORK - 1)
    r = client.post("/v1/jobs", json=JOB, headers=ALICE)
    assert (r.status_code, r.json()) == (
        422,
        {
            "detail": f"this job asks for {WORK:,} target evaluations (population 10 x "
            f"generations 3 x {TARGETS} targets), over the {WORK - 1:,} one job may: use a "
            "smaller population, fewer generations or a coarser pitch"
        },
    )
    assert store.list_jobs("alice") == []
    at_the_limit = make_client(max_job_work=WORK)
    assert at_the_limit.post("/v1/jobs", json=JOB, headers=ALICE).status_code == 202


def test_an_owners_jobs_share_a_budget_and_give_it_back_when_they_end(make_client, store):
    client = make_client(max_owner_work=2 * WORK, quota_retry_after=7)
    a, b = submit(client)["id"], submit(client)["id"]
    assert store.owner_work("alice") == 2 * WORK
    r = client.post("/v1/jobs", json=JOB, headers=ALICE)
    assert (r.status_code, r.headers["retry-after"], r.json()) == (
        429,
        "7",
        {
            "detail": f"your queued and running jobs ask for {2 * WORK:,} target evaluations "
            f"(population x generations x targets) and this one for {WORK:,}: together over "
            f"your budget of {2 * WORK:,}; submit again when some have finished, or make this "
            "one smaller"
        },
    )
    assert len(store.list_jobs("alice")) == 2
    # another owner has a budget of its own
    assert client.post("/v1/jobs", json=JOB, headers=BOB).status_code == 202
    # a cancelled job gives its work back, once
    client.post(f"/v1/jobs/{a}/cancel", headers=ALICE)
    assert store.owner_work("alice") == WORK
    assert not store.cancel(a) and store.owner_work("alice") == WORK
    c = submit(client)["id"]
    # so do a finished and a deleted one (a job whose start could not be queued)
    store.transition(b, state="succeeded")
    store.delete_job(c)
    assert store.owner_work("alice") == 0 and not store.r.exists("crd:owner:alice:work")
    # a resume asks for the whole run's work
    r = client.post(f"/v1/jobs/{a}/resume", json={"generations": 6}, headers=ALICE)
    assert (r.status_code, store.owner_work("alice")) == (202, 10 * 6 * TARGETS)
