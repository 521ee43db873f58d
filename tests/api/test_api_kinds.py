"""The two other kinds of job over HTTP, without workers: a joint-count range (a range job
and one ordinary job per count) and a front (objectives); what is created, what is shown,
what is refused, the owner's quota and cancel."""

from __future__ import annotations

import copy
import json
from typing import Any

from api_helpers import ALICE, QUEUE, submit

from worker import counts, engine

RANGE_ROBOT = {
    "base_position": [0, 0, 0],
    "base_tangent": [0, 1, 0],
    "base_normal": [0, 0, 1],
    "joints": {
        "count": [2, 4],
        "joint": {"base": [4, 30], "spine": [2.173, 26.076], "r_min": 8.3},
        "last": {"top": [36, 60]},
    },
}
RANGE: dict[str, Any] = {
    "problem": {
        "name": "platform_joints",
        "workspace": {"builtin": "mobile_platform"},
        "robot": RANGE_ROBOT,
        "objective": "total_length",
        "alpha": 95,
    },
    "population": 6,
    "generations": 2,
    "seed": 3,
}
FRONT: dict[str, Any] = {
    "problem": {"workspace": {"builtin": "mobile_platform"}},
    "population": 8,
    "generations": 2,
    "seed": 4,
    "objectives": ["total_length", "reach"],
    "alpha": 80,
}


def start_messages(store) -> list[str]:
    return [json.loads(m)["headers"]["argsrepr"] for m in store.r.lrange(QUEUE, 0, -1)]


def test_a_range_makes_one_ordinary_job_per_count(client, store):
    r = client.post("/v1/jobs", json=RANGE, headers=ALICE)
    assert r.status_code == 202, r.text
    parent = r.json()
    assert r.headers["location"] == f"/v1/jobs/{parent['id']}"
    assert parent["kind"] == "counts" and parent["state"] == "queued"
    assert [c["joints"] for c in parent["counts"]] == [2, 3, 4]
    # 2 joints: 5 free lengths (base, spine; base, spine, top), 3: 7, 4: 9
    assert (parent["evaluations_total"], parent["generations"]) == (3 * 12, 3 * 2)
    assert parent["variables"] == [] and parent["objective"] == "total_length"
    ids = [c["id"] for c in parent["counts"]]
    # each count's job is started as any job; the range job runs nothing itself
    assert sorted(start_messages(store)) == sorted(f"['{i}']" for i in ids)
    for n, cid in zip([2, 3, 4], ids, strict=True):
        child = client.get(f"/v1/jobs/{cid}", headers=ALICE).json()
        assert (child["kind"], child["parent"], child["joints"]) == ("run", parent["id"], n)
        assert len(child["variables"]) == 2 * n + 1
        assert child["evaluations_total"] == 12 and child["seed"] == 3
        spec = store.job(cid)["spec"]
        assert spec["problem"]["name"] == f"platform_joints-{n}j"
        assert len(spec["problem"]["robot"]["joints"]) == n
    # the range job's spec keeps the range as given; its list entry shows its counts
    assert store.job(parent["id"])["spec"]["problem"]["robot"] == RANGE_ROBOT
    listed = client.get("/v1/jobs", headers=ALICE).json()["data"]
    assert [j["id"] for j in listed] == [*reversed(ids), parent["id"]]
    assert listed[-1]["counts"] == parent["counts"]


def test_a_range_takes_one_job_slot_per_count_and_says_so(make_client, store):
    client = make_client(max_jobs_per_owner=4)
    submit(client)  # one ordinary job: 3 slots left, a range of 3 fits
    parent = submit(client, RANGE)
    assert store.active_count("alice") == 4  # its three counts and the first job
    one_more = {**RANGE, "seed": 9}
    r = client.post("/v1/jobs", json=one_more, headers=ALICE)
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 0
    assert r.json() == {
        "detail": "a joint-count range of 3 counts runs 3 jobs, one per count; 4 of your jobs "
        "are queued or running and the limit is 4: submit again when some have finished, or "
        "give a narrower range"
    }
    assert len(client.get("/v1/jobs", headers=ALICE).json()["data"]) == 5  # nothing new
    client.post(f"/v1/jobs/{parent['id']}/cancel", headers=ALICE)
    assert store.active_count("alice") == 1  # the counts' slots are free again
    assert submit(client, one_more)["kind"] == "counts"


def test_cancelling_a_range_cancels_its_counts(client, store):
    parent = submit(client, RANGE)
    r = client.post(f"/v1/jobs/{parent['id']}/cancel", headers=ALICE)
    assert r.status_code == 202
    body = r.json()
    assert body["state"] == "cancelled"
    assert [c["state"] for c in body["counts"]] == ["cancelled"] * 3
    # the watchdog's settling leaves a cancelled range job as it is
    assert counts.settle(store, parent["id"]) is True
    assert store.job(parent["id"])["state"] == "cancelled"


def test_a_range_job_ends_with_the_summary_of_its_counts(client, store):
    parent = submit(client, RANGE)
    ids = {c["joints"]: c["id"] for c in parent["counts"]}

    def result(n: int, objective: float | None) -> dict[str, Any]:
        best = None if objective is None else {
            "objective": objective, "reachability": 0.97, "lengths": {"b1": 1.0}, "x": [1.0],
        }  # fmt: skip
        return {"problem": {"objective": "total_length", "unit": "cm", "alpha": 95.0},
                "best": best, "evaluations_done": 12, "wall_seconds": 2.0}  # fmt: skip

    # what a worker writes when a count's job ends; each end is told once, then the summary
    store.transition(ids[2], result=result(2, 90.0), state="succeeded", evaluations_done=12)
    assert counts.settle(store, parent["id"]) is False
    assert counts.settle(store, parent["id"]) is False
    mid = client.get(f"/v1/jobs/{parent['id']}", headers=ALICE).json()
    assert mid["state"] == "running" and mid["evaluations_done"] == 12
    assert [c["state"] for c in mid["counts"]] == ["succeeded", "queued", "queued"]
    store.transition(ids[3], result=result(3, 85.5), state="succeeded", evaluations_done=12)
    store.transition(ids[4], result=result(4, None), state="succeeded", evaluations_done=12)
    assert counts.settle(store, parent["id"]) is True
    done = client.get(f"/v1/jobs/{parent['id']}", headers=ALICE).json()
    assert done["state"] == "succeeded" and done["evaluations_done"] == 36
    assert done["best"] == {"x": [1.0], "objective": 85.5, "reachability": 0.97,
                            "lengths": {"b1": 1.0}}  # fmt: skip
    events = [(k, d) for _, k, d in store.events(parent["id"])]
    assert events == [
        ("state", {"state": "running"}),
        ("count", {"joints": 2, "job": ids[2], "state": "succeeded", "best_objective": None}),
        ("count", {"joints": 3, "job": ids[3], "state": "succeeded", "best_objective": None}),
        ("count", {"joints": 4, "job": ids[4], "state": "succeeded", "best_objective": None}),
        ("state", {"state": "succeeded"}),
    ]
    res = client.get(f"/v1/jobs/{parent['id']}/result", headers=ALICE).json()
    row = {"evaluations": 12, "wall_seconds": 2.0}
    best3 = {"objective": 85.5, "reachability": 0.97, "lengths": {"b1": 1.0}, "x": [1.0]}
    assert res == {
        "problem": {"name": "platform_joints", "objective": "total_length", "unit": "cm",
                    "alpha": 95.0},
        "joint_counts": [2, 3, 4],
        "by_joints": [
            {"joints": 2, "best": {**best3, "objective": 90.0}, "job": ids[2],
             "result": f"/v1/jobs/{ids[2]}/result", **row},
            {"joints": 3, "best": best3, "job": ids[3], "result": f"/v1/jobs/{ids[3]}/result",
             **row},
            {"joints": 4, "best": None, "job": ids[4], "result": f"/v1/jobs/{ids[4]}/result",
             **row},
        ],
        "best": {"joints": 3, **best3, "job": ids[3], "result": f"/v1/jobs/{ids[3]}/result"},
        "evaluations_done": 36,
        "wall_seconds": 6.0,
        "not_run": [],
    }  # fmt: skip


def test_a_bad_count_of_a_range_is_refused_naming_the_count(client, store):
    bad = copy.deepcopy(RANGE)
    bad["problem"]["robot"]["joints"]["count"] = [3, 2]
    r = client.post("/v1/jobs", json=bad, headers=ALICE)
    assert r.status_code == 422
    assert "count: [3, 2] must satisfy 1 <= fewest <= most" in r.text
    assert client.get("/v1/jobs", headers=ALICE).json()["count"] == 0
    front_of_range = {**RANGE, "objectives": ["total_length", "reach"]}
    r = client.post("/v1/jobs", json=front_of_range, headers=ALICE)
    assert r.status_code == 422 and "a joint-count range searches one best per count" in r.text


def test_a_front_job_says_what_it_searches(client, store):
    job = submit(client, FRONT)
    assert (job["kind"], job["algorithm"], job["objectives"], job["alpha"]) == (
        "front", "nsga2-lhs", ["total_length", "reach"], 80.0,
    )  # fmt: skip
    assert (job["objective"], job["unit"], job["evaluations_total"]) == ("total_length", "cm", 16)
    assert job["front_size"] is None and job["counts"] is None
    assert start_messages(store) == [f"['{job['id']}']"]
    spec = store.job(job["id"])["spec"]
    assert (spec["objectives"], spec["alpha"], spec["population"]) == (
        ["total_length", "reach"], 80.0, 8,
    )  # fmt: skip
    torque = submit(client, {**FRONT, "objectives": ["total_length", "total_min_torque"]})
    assert (torque["objective"], torque["unit"]) == ("total_min_torque", "N m")


def test_front_settings_that_make_no_sense_are_refused(client):
    cases = [
        ({**FRONT, "objectives": ["total_length"]}, "List should have at least 2 items"),
        ({**FRONT, "objectives": ["reach", "reach"]}, "give two or three different names"),
        ({**FRONT, "objectives": ["total_length", "speed"]}, "Input should be 'total_length'"),
        ({**FRONT, "algorithm": "eda"}, "a front is searched with NSGA-II; leave it out"),
        ({**FRONT, "objectives": None}, "alpha: only with objectives"),
    ]
    for body, needle in cases:
        r = client.post("/v1/jobs", json=body, headers=ALICE)
        assert r.status_code == 422 and needle in r.text, (body, r.text)
    assert client.get("/v1/jobs", headers=ALICE).json()["count"] == 0


def test_a_front_job_resumes_from_its_saved_run_and_a_range_does_not(client, store):
    from worker import front

    job = submit(client, FRONT)
    jid = job["id"]
    front.run_front_job(store, jid, lambda j, spec: engine.job_problem(store, j, spec))
    assert store.job(jid)["state"] == "succeeded"
    assert len(store.saved_run(jid)["history"]) == 2  # saved after each generation
    r = client.post(f"/v1/jobs/{jid}/resume", json={"generations": 2}, headers=ALICE)
    assert (r.status_code, r.json()) == (
        422,
        {"detail": "generations (2) must exceed the 2 this run has done"},
    )
    longer = client.post(f"/v1/jobs/{jid}/resume", json={"generations": 3}, headers=ALICE)
    assert longer.status_code == 202, longer.text
    new = longer.json()
    assert (new["kind"], new["resumed_from"], new["generations"]) == ("front", jid, 3)
    assert (new["objectives"], new["alpha"], new["evaluations_total"]) == (
        ["total_length", "reach"], 80.0, 24,
    )  # fmt: skip
    rng = submit(client, RANGE)
    r = client.post(f"/v1/jobs/{rng['id']}/resume", json={"generations": 3}, headers=ALICE)
    assert (r.status_code, r.json()) == (
        409,
        {"detail": "a counts job cannot be resumed, only a single run or a front"},
    )
