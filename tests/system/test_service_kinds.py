"""A front job and a joint-count range job end to end over HTTP (redis-server, uvicorn and
Celery workers): each equals the in-process run of the same seed."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from dataclasses import replace
from itertools import pairwise

import httpx
import pytest
import yaml
from service_harness import ALICE

from core.run import LocalEvaluator, Run, run_local
from core.run.front import front_dict, run_front
from core.spec import ProblemSpec
from core.spec.counts import expand
from worker.jobs import job_settings

pytestmark = pytest.mark.slow

FRONT = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "population": 8,
    "generations": 3,
    "seed": 4,
    "mode": "fast",
    "objectives": ["total_length", "reach"],
    "alpha": 80,
}
RANGE_PROBLEM = {
    "name": "platform_joints",
    "workspace": {"builtin": "mobile_platform"},
    "robot": {
        "base_position": [0, 0, 0],
        "base_tangent": [0, 1, 0],
        "base_normal": [0, 0, 1],
        "joints": {
            "count": [2, 3],
            "joint": {"base": [4, 30], "spine": [2.173, 26.076], "r_min": 8.3},
            "last": {"top": [36, 60]},
        },
    },
    "objective": "total_length",
    "alpha": 95,
}
RANGE = {"problem": RANGE_PROBLEM, "population": 6, "generations": 2, "seed": 3, "mode": "fast"}


def submit(service, body) -> dict:
    r = httpx.post(f"{service.url}/v1/jobs", json=body, headers=ALICE, timeout=60)
    assert r.status_code == 202, r.text
    return r.json()


def wait(service, jid, timeout=300) -> tuple[dict, float]:
    t0 = time.time()
    while time.time() - t0 < timeout:
        job = httpx.get(f"{service.url}/v1/jobs/{jid}", headers=ALICE, timeout=10).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job, time.time() - t0
        time.sleep(0.2)
    raise AssertionError(f"job {jid} did not end in {timeout} s")


def result(service, jid) -> dict:
    return httpx.get(f"{service.url}/v1/jobs/{jid}/result", headers=ALICE, timeout=30).json()


def test_a_front_job_equals_the_in_process_front(service):
    job = submit(service, FRONT)
    seen: set[int] = set()
    t0 = time.time()
    while True:  # progress while it runs: the front's size, generation by generation
        snap = httpx.get(f"{service.url}/v1/jobs/{job['id']}", headers=ALICE, timeout=10).json()
        if snap["state"] == "running":
            seen.add(snap["generation"])
        if snap["state"] in ("succeeded", "failed", "cancelled"):
            break
        assert time.time() - t0 < 300
        time.sleep(0.05)
    took = time.time() - t0
    assert snap["state"] == "succeeded", snap
    res = result(service, job["id"])
    problem = replace(ProblemSpec.model_validate(FRONT["problem"]).to_problem(), alpha=80.0)
    ref = front_dict(run_front(
        problem, FRONT["objectives"], population=8, generations=3, seed=4, mode="fast",
        workers=1,
    ))  # fmt: skip
    assert res["front"] == ref["front"] and len(res["front"]) >= 2
    assert res["history"] == ref["history"]
    assert res["objectives"] == ref["objectives"]
    assert res["evaluations_done"] == 24 and snap["evaluations_done"] == 24
    assert snap["front_size"] == len(ref["front"]) and snap["algorithm"] == "nsga2-lhs"
    # every front point is certified: its reached mask counts its reachability exactly
    for pt in res["front"]:
        assert sum(pt["reached"]) == round(pt["reachability"] * len(pt["reached"]))
        assert pt["reachability"] >= 0.80 and pt["feasible"]
    events = httpx.get(f"{service.url}/v1/jobs/{job['id']}/events", headers=ALICE, timeout=30)
    lines = events.text.splitlines()
    gens = [json.loads(data[6:]) for kind, data in pairwise(lines)
            if kind == "event: generation"]  # fmt: skip
    assert [g["generation"] for g in gens] == [0, 1, 2]
    assert [g["front_size"] for g in gens] == [h["front_size"] for h in ref["history"]]
    print(f"\nfront job (population 8, 3 generations): {took:.1f} s from submit to its end; "
          f"{len(res['front'])} designs on the front")  # fmt: skip


def test_a_front_job_cancelled_and_resumed_ends_with_the_uninterrupted_front(service):
    """Cancelled once it has recorded a generation, resumed by POST .../resume, then run
    longer: each end is the in-process front of that many generations."""
    body = {**FRONT, "generations": 6}
    jid = submit(service, body)["id"]
    t0 = time.time()
    while (
        httpx.get(f"{service.url}/v1/jobs/{jid}", headers=ALICE, timeout=10).json()["generation"]
        < 1
    ):
        assert time.time() - t0 < 300
        time.sleep(0.05)
    r = httpx.post(f"{service.url}/v1/jobs/{jid}/cancel", headers=ALICE, timeout=30)
    assert r.status_code == 202, r.text
    cancelled, _ = wait(service, jid)
    r = httpx.post(f"{service.url}/v1/jobs/{jid}/resume", headers=ALICE, timeout=30)
    assert r.status_code == 202, r.text
    resumed = r.json()
    assert resumed["resumed_from"] == jid and resumed["generations"] == 6
    done, _ = wait(service, resumed["id"])
    assert done["state"] == "succeeded", done
    problem = replace(ProblemSpec.model_validate(FRONT["problem"]).to_problem(), alpha=80.0)

    def in_process(generations: int) -> dict:
        kw = {"population": 8, "seed": 4, "mode": "fast", "workers": 1}
        d = front_dict(run_front(problem, FRONT["objectives"], generations=generations, **kw))
        d.pop("wall_seconds")
        return d

    res = result(service, resumed["id"])
    res.pop("wall_seconds")
    assert res == in_process(6)
    r = httpx.post(f"{service.url}/v1/jobs/{resumed['id']}/resume", json={"generations": 8},
                   headers=ALICE, timeout=30)  # fmt: skip
    assert r.status_code == 202, r.text
    longer, _ = wait(service, r.json()["id"])
    assert longer["state"] == "succeeded", longer
    res = result(service, longer["id"])
    res.pop("wall_seconds")
    assert res == in_process(8)
    print(f"\nfront job cancelled at generation {cancelled['generation']} of 6, resumed to 6 "
          f"and run on to 8: both the in-process front")  # fmt: skip


def in_process_best(spec: ProblemSpec, body: dict) -> dict | None:
    problem = spec.to_problem()
    with LocalEvaluator(problem, "fast", workers=1) as ev:
        run = run_local(Run(problem, job_settings({**body, "algorithm": "eda"})), ev)
    best = run.best_so_far()
    if best is None:
        return None
    return {"x": best.x, "objective": best.objective, "reachability": best.reachability}


def test_a_range_job_runs_one_certified_job_per_count_and_sums_them_up(service):
    body = {**RANGE, "algorithm": "eda"}
    parent = submit(service, body)
    assert parent["kind"] == "counts" and [c["joints"] for c in parent["counts"]] == [2, 3]
    done, took = wait(service, parent["id"])
    assert done["state"] == "succeeded", done
    assert [c["state"] for c in done["counts"]] == ["succeeded", "succeeded"]
    assert done["evaluations_done"] == done["evaluations_total"] == 2 * 6 * 2
    s = result(service, parent["id"])
    per_count = expand(json.loads(json.dumps(RANGE_PROBLEM)))
    refs = {n: in_process_best(spec, body) for n, spec in per_count.items()}
    assert s["joint_counts"] == [2, 3]
    for row in s["by_joints"]:
        ref = refs[row["joints"]]
        child = result(service, row["job"])  # each count's result, certified as any job's
        assert row["result"] == f"/v1/jobs/{row['job']}/result"
        if ref is None:  # no feasible design in so short a run, in-process either
            assert row["best"] is None and child["best"] is None
            continue
        assert {k: row["best"][k] for k in ref} == ref
        assert child["best"]["x"] == ref["x"] and len(child["best"]["reached"]) > 0
    feasible = {n: r for n, r in refs.items() if r is not None}
    assert feasible, "no count found a feasible design: the test would check no best"
    overall = min(feasible, key=lambda n: (feasible[n]["objective"], n))
    assert s["best"]["joints"] == overall and s["best"]["x"] == feasible[overall]["x"]
    assert done["best"]["objective"] == feasible[overall]["objective"]
    print(f"\nrange job (2..3 joints, population 6, 2 generations each): {took:.1f} s from "
          "submit to its end")  # fmt: skip


def test_cli_submits_a_range_problem_file_and_a_front(service, tmp_path):
    problem = tmp_path / "platform_joints.yaml"
    problem.write_text(yaml.safe_dump(RANGE_PROBLEM))
    auth = ["--server", service.url, "--token", "tok-alice-0123456789"]

    def crdesign(*args):
        return subprocess.run([sys.executable, "-m", "api.cli", *args], capture_output=True,
                              text=True, timeout=300)  # fmt: skip

    p = crdesign("submit", str(problem), "--population", "6", "--generations", "2", "--seed",
                 "3", "--algorithm", "eda", "--watch", "--quiet", *auth)  # fmt: skip
    assert p.returncode == 0, p.stderr
    jid = p.stdout.strip().splitlines()[0]
    assert "2 joints: succeeded" in p.stderr and "3 joints: succeeded" in p.stderr
    s = result(service, jid)
    assert s["joint_counts"] == [2, 3] and s["problem"]["name"] == "platform_joints"
    f = crdesign("submit", "mobile_platform", "--objectives", "total_length,reach", "--alpha",
                 "80", "--population", "8", "--generations", "2", "--seed", "4", "--watch",
                 "--quiet", *auth)  # fmt: skip
    assert f.returncode == 0, f.stderr
    assert "non-dominated feasible designs over total_length, reach" in f.stderr
    fid = f.stdout.strip().splitlines()[0]
    out = tmp_path / "front"
    r = crdesign("result", fid, "--out", str(out), *auth)
    assert r.returncode == 0 and f"front written to {out}/" in r.stdout
    front = result(service, fid)["front"]
    assert len((out / "front.csv").read_text().splitlines()) == 1 + len(front)
    assert (out / "front.png").stat().st_size > 0
