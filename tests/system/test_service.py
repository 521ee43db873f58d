"""The service end to end over HTTP: results equal the in-process run, faults survived."""

from __future__ import annotations

import json
import signal
import threading
import time

import httpx
import numpy as np
import pytest
from pictures import assert_report_pictures
from service_harness import ALICE, BOB

from core.optim import ALGORITHMS, DEFAULT_ALGORITHM
from core.problem.builtins import builtin
from core.run import LocalEvaluator, Run, run_local
from core.spec import ProblemSpec
from worker.jobs import job_settings
from worker.store import JobStore

pytestmark = pytest.mark.slow
PEERS = [a for a in ALGORITHMS if ALGORITHMS[a].peer]


def job_body(population=10, generations=3, seed=1, mode="fast", problem="mobile_platform",
             algorithm="eda"):  # fmt: skip
    spec = ProblemSpec.builtin(problem).model_dump(mode="json", exclude_none=True)
    return {"problem": spec, "algorithm": algorithm, "population": population,
            "generations": generations, "seed": seed, "mode": mode}  # fmt: skip


_REFERENCE: dict[str, dict] = {}


def in_process(body: dict) -> dict:
    """The in-process run of the same spec and seed (what `crdesign optimize` computes)."""
    key = json.dumps(body, sort_keys=True)
    if key not in _REFERENCE:
        problem = ProblemSpec.model_validate(body["problem"]).to_problem()
        settings = job_settings(body)
        with LocalEvaluator(problem, settings.mode, workers=1) as ev:
            run = run_local(Run(problem, settings), ev)
        _REFERENCE[key] = run.to_state()
    return _REFERENCE[key]


def strip(history):
    return [{k: v for k, v in h.items() if k != "eval_seconds"} for h in history]


def submit(service, body, headers=ALICE, **kw) -> dict:
    r = httpx.post(f"{service.url}/v1/jobs", json=body, headers=headers, timeout=30, **kw)
    assert r.status_code == 202, r.text
    return r.json()


def wait(service, jid, headers=ALICE, timeout=240, until=("succeeded", "failed", "cancelled"),
         predicate=None) -> dict:  # fmt: skip
    """Poll the snapshot (riding out API restarts) until a state or a predicate holds."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            r = httpx.get(f"{service.url}/v1/jobs/{jid}", headers=headers, timeout=10)
            if r.status_code == 200:
                job = r.json()
                if job["state"] in until or (predicate is not None and predicate(job)):
                    return job
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"job {jid} did not get there in {timeout} s")


def assert_matches_in_process(service, jid, body):
    job = wait(service, jid)
    assert job["state"] == "succeeded", job
    ref = in_process(body)
    total = body["population"] * body["generations"]
    assert job["evaluations_done"] == total  # nothing lost, nothing counted twice
    res = httpx.get(f"{service.url}/v1/jobs/{jid}/result", headers=ALICE, timeout=30).json()
    assert strip(res["history"]) == strip(ref["history"])
    best = min((e for e in ref["evaluations"] if e["feasible"]), key=lambda e: e["objective"])
    assert res["best"]["x"] == best["x"] and res["best"]["objective"] == best["objective"]
    assert len(res["best"]["reached"]) == service_targets()
    return res


def service_targets() -> int:
    return builtin("mobile_platform").workspace.n_targets


@pytest.mark.parametrize("algorithm", ["eda", DEFAULT_ALGORITHM, *PEERS])
def test_a_job_over_http_equals_the_in_process_run(service, algorithm):
    # each generation's asks go to the Celery workers; the library optimisers' state is
    # rebuilt by replay wherever a generation is recorded
    body = job_body(seed=1, algorithm=algorithm)
    job = submit(service, body)
    assert_matches_in_process(service, job["id"], body)


# no wall-time bound on the recovery (a loaded machine stretches it): its figure is printed,
# and wait()'s deadline still fails a job that never ends


def store(service) -> JobStore:
    return JobStore.from_url(service.redis.url)


def wait_for_lease(service, jid, worker: str) -> None:
    """Until a worker whose name starts with `worker` is running one of the job's messages."""
    deadline = time.time() + 60
    while time.time() < deadline:
        leases = store(service).leases().values()
        if any(ls["jid"] == jid and ls["state"] == "running" and
               ls["worker"].startswith(f"{worker}@") for ls in leases):  # fmt: skip
            return
        time.sleep(0.02)
    raise AssertionError(f"{worker} never ran a message of {jid}")


def recovered(service, jid, body, fault: float, what: str) -> float:
    res = assert_matches_in_process(service, jid, body)
    end = store(service).job(jid)["updated_at"]
    print(f"\n{what}: {end - fault:.1f} s from the fault to the job's end "
          f"({res['evaluations_done']} evaluations, each recorded once)")  # fmt: skip
    return end - fault


def resent(service, jid) -> list[str]:
    """The watchdog's log lines about messages of the job it sent again."""
    return [line for log in service.logs.glob("w*.log") for line in log.read_text().splitlines()
            if f"watchdog: {jid}:" in line and "sent again" in line]  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_worker_stopped_mid_generation(service, sig):
    # the kill lands in the last generation's first messages: the rest of the job is a few
    # seconds of work, the recovery is what the figure measures
    body = job_body(population=8, generations=2, seed=2 if sig == signal.SIGKILL else 12,
                    mode="paper")  # fmt: skip
    job = submit(service, body)
    wait(service, job["id"], predicate=lambda j: j["generation"] >= 1)
    wait_for_lease(service, job["id"], "w0")
    fault = time.time()
    if sig == signal.SIGKILL:
        service.kill_worker("w0")  # its pool process too, the whole process group
    else:
        service.workers["w0"].send_signal(sig)  # what docker stop sends a container's PID 1
    try:
        recovered(service, job["id"], body, fault, f"worker {sig.name}")
        if sig == signal.SIGKILL:  # its message was sent again, not left to the broker
            (line,) = resent(service, job["id"])
            assert "its worker w0@" in line and "is gone" in line
    finally:
        if sig == signal.SIGTERM:
            service.workers.pop("w0").wait(60)
        service.start_worker("w0")
        service.wait_ready(2)


def test_redis_restarted_mid_job(service):
    body = job_body(population=8, generations=2, seed=3, mode="paper")
    job = submit(service, body)
    wait(service, job["id"], predicate=lambda j: j["generation"] >= 1)
    fault = time.time()
    service.redis.restart()
    recovered(service, job["id"], body, fault, "Redis restart")


def test_api_restarted_mid_job(service):
    body = job_body(population=8, generations=2, seed=4, mode="paper")
    job = submit(service, body)
    wait(service, job["id"], predicate=lambda j: j["generation"] >= 1)
    fault = time.time()
    service.stop_api()
    time.sleep(1.0)
    service.start_api()
    recovered(service, job["id"], body, fault, "API restart")


def test_cancel_stops_the_job(service):
    body = job_body(population=12, generations=10, seed=5, mode="paper")
    job = submit(service, body)
    wait(service, job["id"], predicate=lambda j: j["evaluations_done"] >= 3)
    r = httpx.post(f"{service.url}/v1/jobs/{job['id']}/cancel", headers=ALICE, timeout=10)
    assert r.status_code == 202 and r.json()["state"] == "cancelled"
    # what was in flight finishes and nothing new starts: waited for (no lease and no
    # pending message of the job is left), not slept on
    s = store(service)
    deadline = time.monotonic() + 120
    while any(ls["jid"] == job["id"] for ls in s.leases().values()) or s.pending(job["id"]):
        assert time.monotonic() < deadline, "the cancelled job still has work in flight"
        time.sleep(0.05)
    j = wait(service, job["id"])
    assert j["state"] == "cancelled" and j["generation"] <= 1
    assert j["evaluations_done"] <= 2 * 12


def best_so_far(service, jid, headers=ALICE, timeout=120) -> dict:
    """The result of a cancelled job, once a worker has certified its best so far."""
    deadline = time.monotonic() + timeout
    while True:
        r = httpx.get(f"{service.url}/v1/jobs/{jid}/result", headers=headers, timeout=10)
        if r.status_code == 200:
            return r.json()
        assert (r.status_code, r.headers.get("retry-after")) == (409, "2"), r.text
        assert time.monotonic() < deadline, "the best so far was never certified"
        time.sleep(0.2)


def resume(service, jid, body=None, headers=ALICE) -> dict:
    r = httpx.post(f"{service.url}/v1/jobs/{jid}/resume", json=body, headers=headers, timeout=30)
    assert r.status_code == 202, r.text
    return r.json()


def test_a_cancelled_job_keeps_its_best_so_far_and_resumes_to_the_uninterrupted_result(service):
    body = job_body(population=10, generations=8, seed=9)
    job = submit(service, body)
    wait(service, job["id"], predicate=lambda j: j["generation"] >= 2)
    r = httpx.post(f"{service.url}/v1/jobs/{job['id']}/cancel", headers=ALICE, timeout=10)
    assert r.status_code == 202, r.text
    partial = best_so_far(service, job["id"])
    k = partial["generations_done"]
    assert 2 <= k < 8 and partial["settings"]["generations"] == 8
    ref = in_process(body)
    # the first k generations of the uninterrupted run, its best then, certified
    assert strip(partial["history"]) == strip(ref["history"][:k])
    assert partial["best"]["x"] == ref["history"][k - 1]["best_x"]
    assert len(partial["best"]["reached"]) == service_targets()
    resumed = resume(service, job["id"])
    assert (resumed["resumed_from"], resumed["generations"]) == (job["id"], 8)
    assert_matches_in_process(service, resumed["id"], body)
    # and a succeeded run runs longer: the result of a run of that many generations
    longer = resume(service, resumed["id"], {"generations": 10})
    assert_matches_in_process(service, longer["id"], {**body, "generations": 10})


def read_sse(service, jid, last_id=None, timeout=120):
    headers = dict(ALICE)
    if last_id:
        headers["Last-Event-ID"] = last_id
    events, ev = [], {}
    with httpx.stream("GET", f"{service.url}/v1/jobs/{jid}/events", headers=headers,
                      timeout=httpx.Timeout(10, read=timeout)) as r:  # fmt: skip
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("text/event-stream")
        for line in r.iter_lines():
            if line.startswith(":"):
                continue
            if line:
                k, _, v = line.partition(":")
                ev[k] = v.strip()
            elif ev:
                events.append((ev["id"], ev["event"], json.loads(ev["data"])))
                ev = {}
    return events


def test_sse_delivers_generations_in_order_and_resumes(service):
    body = job_body(generations=4, seed=6)
    job = submit(service, body)
    live = read_sse(service, job["id"])  # opened while running, ends with the final state
    gens = [d["generation"] for _, k, d in live if k == "generation"]
    assert gens == [0, 1, 2, 3]
    assert live[-1][1] == "state" and live[-1][2]["state"] == "succeeded"
    ids = [i for i, _, _ in live]
    assert ids == sorted(ids, key=lambda s: tuple(map(int, s.split("-"))))
    resumed = read_sse(service, job["id"], last_id=live[1][0])
    assert resumed == live[2:]


def test_owners_are_isolated(service):
    job = submit(service, job_body(generations=1, seed=7))
    for method, path in [("GET", ""), ("GET", "/result"), ("POST", "/cancel"), ("GET", "/events")]:
        r = httpx.request(method, f"{service.url}/v1/jobs/{job['id']}{path}", headers=BOB,
                          timeout=10)  # fmt: skip
        assert r.status_code == 404 and r.json() == {"detail": "job not found"}
    listed = httpx.get(f"{service.url}/v1/jobs", headers=BOB, timeout=10).json()["data"]
    ids = [j["id"] for j in listed]
    assert job["id"] not in ids
    wait(service, job["id"])


@pytest.mark.parametrize(
    "change, status, needle",
    [
        (lambda b: b["problem"].update(alpha=0), 422, "alpha"),
        (lambda b: b["problem"].update(alpha=101), 422, "alpha"),
        (lambda b: b.update(colour="red"), 422, "colour"),
        (lambda b: b["problem"]["workspace"].update(builtin=None, id="nope"), 422, "nope"),
        (lambda b: b.update(population=10_000), 422, "population"),
    ],
)
def test_bad_jobs_get_4xx_and_create_nothing(service, change, status, needle):
    before = httpx.get(f"{service.url}/v1/jobs", headers=ALICE, timeout=10).json()["count"]
    body = job_body()
    change(body)
    r = httpx.post(f"{service.url}/v1/jobs", json=body, headers=ALICE, timeout=10)
    assert r.status_code == status and needle in r.text
    after = httpx.get(f"{service.url}/v1/jobs", headers=ALICE, timeout=10).json()["count"]
    assert after == before


def test_ten_concurrent_jobs_from_two_owners(service):
    bodies = [job_body(population=6, generations=2, seed=100 + i) for i in range(10)]
    jobs: list[tuple[dict, dict]] = [None] * 10  # type: ignore[list-item]

    def go(i):
        who = ALICE if i % 2 == 0 else BOB
        jobs[i] = (submit(service, bodies[i], headers=who), who)

    threads = [threading.Thread(target=go, args=(i,)) for i in range(10)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    for (job, who), body in zip(jobs, bodies, strict=True):
        done = wait(service, job["id"], headers=who)
        assert done["state"] == "succeeded"
        res = httpx.get(f"{service.url}/v1/jobs/{job['id']}/result", headers=who,
                        timeout=30).json()  # fmt: skip
        assert strip(res["history"]) == strip(in_process(body)["history"])


def test_cli_submit_watch_status_and_result(service, tmp_path):
    import subprocess
    import sys

    def crdesign(*args):
        return subprocess.run([sys.executable, "-m", "api.cli", *args], capture_output=True,
                              text=True, timeout=300)  # fmt: skip

    auth = ["--server", service.url, "--token", "tok-alice-0123456789"]
    p = crdesign("submit", "mobile_platform", "--population", "8", "--generations", "2",
                 "--seed", "9", "--watch", "--quiet", *auth)  # fmt: skip
    assert p.returncode == 0, p.stderr
    jid = p.stdout.strip().splitlines()[0]
    assert "succeeded, generation 2/2, evaluations 16/16" in p.stderr
    s = crdesign("status", jid, "--json", *auth)
    assert json.loads(s.stdout)["state"] == "succeeded"
    out = tmp_path / "report"
    r = crdesign("result", jid, "--out", str(out), *auth)
    assert r.returncode == 0 and f"report written to {out}/" in r.stdout
    for name in ("result.json", "history.csv", "convergence.png", "design.png"):
        assert (out / name).stat().st_size > 0
    # submit without --algorithm runs the default
    body = job_body(population=8, generations=2, seed=9, algorithm=DEFAULT_ALGORITHM)
    res = json.loads((out / "result.json").read_text())
    reached = np.asarray(res["view"]["reached"], dtype=bool)
    feasible = sum(h["best_objective"] is not None for h in res["history"])
    assert_report_pictures(out, int(reached.sum()), int((~reached).sum()), feasible)
    assert strip(res["history"]) == strip(in_process(body)["history"])
    bad = crdesign("status", jid, "--server", service.url, "--token", "wrong")
    assert bad.returncode == 2 and "401" in bad.stderr
    # run longer from the command line: the result of a 4-generation run
    more = crdesign("resume", jid, "--generations", "4", "--watch", "--quiet", *auth)
    assert more.returncode == 0, more.stderr
    assert "succeeded, generation 4/4, evaluations 32/32" in more.stderr
    longer = json.loads(crdesign("status", more.stdout.split()[0], "--json", *auth).stdout)
    assert longer["resumed_from"] == jid
    assert strip(longer["history"]) == strip(in_process({**body, "generations": 4})["history"])
    again = crdesign("resume", jid, *auth)
    assert again.returncode == 2
    assert "give generations, the run's total: more than the 2 it has done" in again.stderr
    done = crdesign("cancel", jid, *auth)
    assert done.returncode == 2
    assert "job is succeeded; only queued or running jobs can be cancelled" in done.stderr


@pytest.mark.parametrize("name", ["through_hatch", "spot_welding_oriented"])
def test_constrained_builtins_over_http_equal_the_in_process_run(service, name):
    """The two built-ins with task constraints run through the service exactly as
    in-process, and the result carries every certificate's tip direction and what the 3D
    view draws of the constraints."""
    body = job_body(population=6, generations=2, seed=0, problem=name)  # seed 0: a feasible design
    job = submit(service, body)
    final = wait(service, job["id"], timeout=600)
    assert final["state"] == "succeeded", final
    ref = in_process(body)
    res = httpx.get(f"{service.url}/v1/jobs/{job['id']}/result", headers=ALICE, timeout=30).json()
    assert strip(res["history"]) == strip(ref["history"])
    best = res["best"]
    n = builtin(name).workspace.n_targets
    assert len(best["tip_direction"]) == n
    assert sum(t is not None for t in best["tip_direction"]) == sum(best["reached"])
    if name == "through_hatch":
        assert res["view"]["obstacles"][0]["label"] == "bulkhead"
    else:
        assert len(res["view"]["directions"]) == n
