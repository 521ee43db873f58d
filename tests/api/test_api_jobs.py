"""Jobs over HTTP: creation, validation before anything exists, ownership, cancel, result."""

import json
from dataclasses import asdict
from typing import get_args

import pytest
from api_helpers import ALICE, BOB, JOB, QUEUE, ROBOT, submit

from api.cli import build_parser
from api.schemas import Algorithm, JobCreate
from core.optim import ALGORITHMS, DEFAULT_ALGORITHM
from core.run import GenerationRecord, Settings
from worker import engine
from worker.jobs import job_settings
from worker.states import STATES


def test_one_algorithm_registry_for_the_schemas_the_runner_the_cli_and_meta(client):
    names = list(ALGORITHMS)
    assert list(get_args(Algorithm)) == names
    enum = JobCreate.model_json_schema()["properties"]["algorithm"]["anyOf"][0]["enum"]
    assert enum == names
    assert client.get("/v1/meta", headers=ALICE).json()["algorithms"] == names
    assert client.get("/v1/meta", headers=ALICE).json()["default_algorithm"] == DEFAULT_ALGORITHM
    for name in names:
        assert Settings(algorithm=name).algorithm == name
    optimize = build_parser()._subparsers._group_actions[0].choices["optimize"]
    (action,) = [a for a in optimize._actions if a.dest == "algorithm"]
    assert list(action.choices) == names


def test_create_queues_one_start_message_and_stores_a_spec_the_worker_reads(client, store):
    r = client.post("/v1/jobs", json=JOB, headers=ALICE)
    assert r.status_code == 202
    job = r.json()
    assert r.headers["location"] == f"/v1/jobs/{job['id']}"
    assert store.r.llen(QUEUE) == 1
    message = json.loads(store.r.lindex(QUEUE, 0))
    assert message["headers"]["task"] == "crdesign.start_job"
    assert message["headers"]["argsrepr"] == f"['{job['id']}']"

    snap = client.get(f"/v1/jobs/{job['id']}", headers=ALICE)
    assert snap.status_code == 200
    body = snap.json()
    assert body == job
    assert body["state"] == "queued"
    assert (body["population"], body["generations"], body["evaluations_total"]) == (10, 3, 30)
    assert (body["generation"], body["evaluations_done"], body["best"]) == (0, 0, None)
    assert (body["history"], body["error"]) == ([], None)

    spec = store.job(job["id"])["spec"]
    assert spec["algorithm"] == DEFAULT_ALGORITHM and spec["seed"] == 2 and spec["mode"] == "fast"
    settings = job_settings(spec)
    assert (settings.population, settings.generations, settings.seed) == (10, 3, 2)


def test_population_and_generations_default_to_the_problems(client):
    job = submit(client, {"problem": {"workspace": {"builtin": "mobile_platform"}}})
    assert (job["population"], job["generations"], job["evaluations_total"]) == (100, 20, 2000)


def test_list_shows_the_callers_jobs_newest_first(client):
    first, second = submit(client)["id"], submit(client)["id"]
    r = client.post("/v1/jobs", json=JOB, headers=BOB)
    assert r.status_code == 202
    mine = client.get("/v1/jobs", headers=ALICE).json()
    assert mine["count"] == 2
    assert [j["id"] for j in mine["data"]] == [second, first]
    theirs = client.get("/v1/jobs", headers=BOB).json()
    assert [j["id"] for j in theirs["data"]] == [r.json()["id"]]


@pytest.mark.parametrize(
    "method, suffix", [("get", ""), ("get", "/result"), ("post", "/cancel"), ("get", "/events")]
)
def test_others_jobs_and_missing_ones_are_not_found(client, store, method, suffix):
    jid = submit(client)["id"]
    for path, headers in [(f"/v1/jobs/{jid}", BOB), ("/v1/jobs/nope", ALICE)]:
        r = client.request(method, path + suffix, headers=headers)
        assert (r.status_code, r.json()) == (404, {"detail": "job not found"})
    assert store.job(jid)["state"] == "queued"


def test_a_retry_with_the_same_idempotency_key_returns_the_same_job(client, store):
    first = client.post("/v1/jobs", json=JOB, headers={**ALICE, "Idempotency-Key": "k1"})
    again = client.post("/v1/jobs", json=JOB, headers={**ALICE, "Idempotency-Key": "k1"})
    assert (first.status_code, again.status_code) == (202, 202)
    assert again.json() == first.json()
    assert again.headers["location"] == first.headers["location"]
    assert store.r.llen(QUEUE) == 1
    assert client.get("/v1/jobs", headers=ALICE).json()["count"] == 1

    other = submit(client, **{"Idempotency-Key": "k2"})
    bobs = client.post("/v1/jobs", json=JOB, headers={**BOB, "Idempotency-Key": "k1"})
    assert len({first.json()["id"], other["id"], bobs.json()["id"]}) == 3
    assert store.r.llen(QUEUE) == 3

    changed = client.post(
        "/v1/jobs", json={**JOB, "seed": 3}, headers={**ALICE, "Idempotency-Key": "k1"}
    )
    assert (changed.status_code, changed.json()) == (
        422,
        {"detail": "this Idempotency-Key was used for a different job spec"},
    )
    assert store.r.llen(QUEUE) == 3


def test_cancel_a_queued_job_once(client, store):
    jid = submit(client)["id"]
    r = client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE)
    assert r.status_code == 202
    assert r.json()["state"] == "cancelled"
    assert client.get(f"/v1/jobs/{jid}", headers=ALICE).json()["state"] == "cancelled"
    assert store.cancel_requested(jid)
    assert [(k, d) for _, k, d in store.events(jid)] == [("state", {"state": "cancelled"})]
    again = client.post(f"/v1/jobs/{jid}/cancel", headers=ALICE)
    assert (again.status_code, again.json()) == (
        409,
        {"detail": "job is cancelled; only queued or running jobs can be cancelled"},
    )


def test_the_result_is_there_once_the_job_has_succeeded(client, store):
    jid = submit(client)["id"]
    r = client.get(f"/v1/jobs/{jid}/result", headers=ALICE)
    assert (r.status_code, r.json()) == (
        409,
        {"detail": "job is queued; the result is ready when it has succeeded"},
    )
    store.transition(jid, result={"best": {"objective": 1.5}}, state="succeeded")
    r = client.get(f"/v1/jobs/{jid}/result", headers=ALICE)
    assert (r.status_code, r.json()) == (200, {"best": {"objective": 1.5}})


def test_the_snapshot_shows_progress_best_and_history(client, store):
    jid = submit(client)["id"]
    record = GenerationRecord(0, [1.0] * 7, 7.0, 0.97, 7.0, 8.0, 9.0, 10.0, 11.0, 4, 0.5)
    best = {"x": [1.0] * 7, "objective": 7.0, "reachability": 0.97,
            "lengths": {f"l_{i}": 1.0 for i in range(7)}}  # fmt: skip
    store.commit(jid, "alice", ("state", "queued"), run={"history": [asdict(record)]},
                 fields={"state": "running", "generation": 1, "evaluations_done": 10,
                         "best": best})  # fmt: skip
    body = client.get(f"/v1/jobs/{jid}", headers=ALICE).json()
    assert body["state"] == "running"
    assert (body["generation"], body["evaluations_done"]) == (1, 10)
    assert body["best"] == best
    assert body["history"] == [asdict(record)]
    listed = client.get("/v1/jobs", headers=ALICE).json()["data"][0]
    assert listed["history"] == [] and listed["best"] == best


def test_a_job_on_an_uploaded_workspace(client, store):
    import trimesh

    stl = trimesh.creation.box(extents=(30, 30, 30)).export(file_type="stl")
    wid = client.post("/v1/workspaces", files={"file": ("box.stl", stl)}, headers=ALICE).json()
    body = {"problem": {"workspace": {"id": wid["id"]}, "robot": ROBOT}, "population": 4,
            "generations": 1}  # fmt: skip
    job = submit(client, body)
    problem = engine.job_problem(store, job["id"], store.job(job["id"])["spec"])
    assert problem.workspace.n_targets == 1000
    # the id is alice's: for bob it does not exist
    r = client.post("/v1/jobs", json=body, headers=BOB)
    assert (r.status_code, r.json()) == (422, {"detail": f"workspace id {wid['id']!r} not found"})


def _problem(**fields):
    return {"problem": {"workspace": {"builtin": "mobile_platform"}, **fields}}


# (body, the FastAPI error's loc, a part of its msg) for pydantic's 422s
INVALID = {
    "nan": ('{"problem": {"workspace": {"builtin": "mobile_platform"}, "alpha": NaN}}',
            ["body", "problem", "alpha"], "finite number"),
    "infinity": ('{"problem": {"workspace": {"builtin": "mobile_platform"}, "sigma": Infinity}}',
                 ["body", "problem", "sigma"], "finite number"),
    "lb > ub": (
        {"problem": {"workspace": {"points": [[10, 0, 30]]},
                     "robot": {"joints": [{"base": [30, 4], "spine": [2, 30], "r_min": 10}]}}},
        ["body", "problem", "robot", "joints", 0, "base", "bounds"],
        "lower bound 30 > upper bound 4"),
    "alpha 0": (_problem(alpha=0), ["body", "problem", "alpha"], "greater than 0"),
    "alpha 101": (_problem(alpha=101), ["body", "problem", "alpha"], "less than or equal to 100"),
    "unknown field": ({**JOB, "colour": "red"}, ["body", "colour"], "Extra inputs"),
    "unknown nested field": (
        {"problem": {"workspace": {"builtin": "mobile_platform", "colour": "red"}}},
        ["body", "problem", "workspace", "colour"], "Extra inputs"),
    "population 1": ({**JOB, "population": 1}, ["body", "population"], "greater than or equal"),
    "boolean seed": ({**JOB, "seed": True}, ["body", "seed"], "valid integer"),
    "string population": ({**JOB, "population": "8"}, ["body", "population"], "valid integer"),
    "malformed workspace id": (
        {"problem": {"workspace": {"id": "nope:events"}, "robot": ROBOT}},
        ["body", "problem", "workspace", "id"], "should match pattern"),
    "unknown algorithm": ({**JOB, "algorithm": "cma"}, ["body", "algorithm"], "'eda'"),
}  # fmt: skip


@pytest.mark.parametrize("body, loc, msg", INVALID.values(), ids=INVALID.keys())
def test_invalid_specs_are_refused_field_by_field(client, store, body, loc, msg):
    if isinstance(body, str):
        r = client.post(
            "/v1/jobs", content=body, headers={**ALICE, "Content-Type": "application/json"}
        )
    else:
        r = client.post("/v1/jobs", json=body, headers=ALICE)
    assert r.status_code == 422
    errors = r.json()["detail"]
    assert [e["loc"] for e in errors] == [loc]
    assert msg in errors[0]["msg"]
    assert_nothing_created(client, store)


# ten targets 40 cm from the base, two 5 m away: ROBOT reaches at most 125 cm
FAR_POINTS = [[x, 0, 40] for x in range(-5, 5)] + [[500, 0, 0], [0, 500, 0]]
# (body, settings, the exact detail) for what only building the problem and the run finds
UNBUILDABLE = {
    "unknown workspace id": (
        {"problem": {"workspace": {"id": "0" * 32}, "robot": ROBOT}}, {},
        f"workspace id '{'0' * 32}' not found"),
    "population above the cap": (
        {**JOB, "population": 5000}, {}, "population 5000 exceeds the limit of 1000"),
    "generations above the cap": (
        {**JOB, "generations": 600}, {}, "generations 600 exceeds the limit of 500"),
    "the problem's population above the cap": (
        _problem(population=50), {"max_population": 40}, "population 50 exceeds the limit of 40"),
    "an stl path": (
        {"problem": {"workspace": {"stl": "/etc/passwd"}, "robot": ROBOT}}, {},
        "workspace.stl: file paths are not accepted here; upload the file (POST /v1/workspaces) "
        "and refer to it with workspace.id"),
    "select with a torque objective": (
        {"problem": {"workspace": {"builtin": "spot_welding"}}, "algorithm": "eda-select"}, {},
        "select generation needs a cheap objective; use it with total_length only"),
    "more points than max_targets": (
        {"problem": {"workspace": {"points": [[10, 0, 30 + i] for i in range(6)]},
                     "robot": ROBOT}}, {"max_targets": 5},
        "workspace.points: too many points: 6 exceed the limit of 5"),
    "a builtin above max_targets": (
        _problem(), {"max_targets": 100},
        "workspace has 1758 targets, more than the limit of 100"),
    "no design can be feasible": (
        {"problem": {"workspace": {"points": FAR_POINTS}, "robot": ROBOT}}, {},
        "no design can be feasible: 2 of 12 targets lie farther from the base than the longest "
        "reach of any design (125 cm), so at most 83.3 % can be reached, less than alpha "
        "(95 %); lower alpha, move the workspace or the base, or raise the length bounds "
        "(allow_infeasible: true runs it anyway)"),
}  # fmt: skip


def test_allow_infeasible_queues_what_no_design_can_make_feasible(client):
    body = {"problem": {"workspace": {"points": FAR_POINTS}, "robot": ROBOT},
            "allow_infeasible": True, "population": 4, "generations": 1}  # fmt: skip
    job = submit(client, body)
    assert job["state"] == "queued"
    assert "at most 83.3 % of the targets can be reached" in " ".join(job["warnings"])


@pytest.mark.parametrize("body, settings, detail", UNBUILDABLE.values(), ids=UNBUILDABLE.keys())
def test_specs_that_cannot_run_are_refused_before_anything_exists(
    make_client, store, body, settings, detail
):
    client = make_client(**settings)
    r = client.post("/v1/jobs", json=body, headers=ALICE)
    assert (r.status_code, r.json()) == (422, {"detail": detail})
    assert_nothing_created(client, store)


def assert_nothing_created(client, store):
    assert client.get("/v1/jobs", headers=ALICE).json() == {"data": [], "count": 0}
    assert store.r.llen(QUEUE) == 0
    assert store.jobs_by_state() == dict.fromkeys(STATES, 0)


def test_a_job_says_what_it_optimises(client):
    body = {"problem": {"workspace": {"builtin": "spot_welding"}}, "population": 4,
            "generations": 1}  # fmt: skip
    job = submit(client, body)
    assert (job["algorithm"], job["seed"], job["mode"]) == (DEFAULT_ALGORITHM, 0, "fast")
    assert (job["objective"], job["unit"], job["n_targets"]) == ("total_min_torque", "N m", 32)
    assert job["variables"] == [
        {"name": n, "lower": lo, "upper": hi}
        for n, lo, hi in zip(
            ["l_b1", "l_s1", "l_b2", "l_s2", "l_b3", "l_s3", "l_t3"],
            [4.0, 2.675, 4.0, 2.173, 4.0, 2.173, 36.0],
            [30.0, 32.1, 30.0, 26.076, 30.0, 26.076, 60.0],
            strict=True,
        )
    ]
    listed = client.get("/v1/jobs", headers=ALICE).json()["data"][0]
    assert listed == {**job, "history": []}


def test_meta_gives_the_names_clients_share(client):
    assert client.get("/v1/meta").status_code == 401
    r = client.get("/v1/meta", headers=ALICE)
    assert r.status_code == 200
    assert r.json() == {
        "job_states": ["queued", "running", "succeeded", "failed", "cancelled"],
        "final_states": ["succeeded", "failed", "cancelled"],
        "objectives": [
            {"name": "total_length", "unit": "cm", "select_applies": True,
             "description": "the sum of the free design lengths"},
            {"name": "total_min_torque", "unit": "N m", "select_applies": False,
             "description": "the sum over targets of the least total joint torque that "
             "reaches each"},
        ],
        "default_objective": "total_length",
        "algorithms": ["cma-feasible", "cma-screen", "eda", "ga", "eda-select", "ga-select",
                       "cma-es", "pymoo-ga", "pymoo-de"],
        "default_algorithm": "cma-screen",
        "modes": ["fast", "paper"],
        "default_mode": "fast",
        "workspace": {
            "formats": {"stl": "STL", "obj": "OBJ", "ply": "PLY", "off": "OFF", "glb": "GLB",
                        "step": "STEP", "csv": "CSV point"},
            "suffixes": [".stl", ".obj", ".ply", ".off", ".glb", ".step", ".stp", ".csv"],
            "units": ["mm", "cm", "m", "in"],
            "default_units": "cm",
            "step_units": "m",
            "default_pitch": 3.0,
            "min_pitch": 0.1,
            "max_pitch": 100.0,
        },
    }  # fmt: skip


@pytest.mark.parametrize("command", [["status", "j1"], ["cancel", "j1"], ["resume", "j1"]])
def test_the_client_names_a_server_it_cannot_reach(command, capsys):
    from api.cli import main
    from api.local import free_port

    server = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    assert main([*command, "--server", server, "--token", "t"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: cannot reach {server}: ")
    assert "Traceback" not in err
