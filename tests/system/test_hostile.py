"""Hostile and absurd input against the running service (uvicorn, redis-server, two Celery
workers): each is refused at submission with a clear 4xx, /healthz keeps answering while
the costliest uploads are built, every worker stays alive and the next valid job succeeds."""

from __future__ import annotations

import json
import statistics
import struct
import threading
import time
from typing import Any

import httpx
import pytest
import trimesh
from service_harness import ALICE

from core.spec import ProblemSpec

pytestmark = pytest.mark.slow


def body(**problem: Any) -> dict[str, Any]:
    spec = ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True)
    for path, value in problem.items():
        *keys, last = path.split("__")
        node = spec
        for k in keys:
            node = node[int(k)] if k.isdigit() else node[k]
        node[last] = value
    return {"problem": spec, "population": 6, "generations": 1, "seed": 1}


POINTS = [[0.0, 0.0, 0.0], [1e4, 1e4, 1e4]]
# (the body, the location of the refused field or the start of the detail)
REFUSED = {
    "points workspace of 100 m at pitch 0.01": (
        body(workspace={"points": POINTS, "pitch": 0.01}),
        ["body", "problem", "workspace", "pitch"]),
    "built-in spot_welding at pitch 0.1": (
        body(workspace={"builtin": "spot_welding", "pitch": 0.1}),
        "workspace.builtin: grid too large"),
    "lengths 1e307 to 1e308": (
        body(robot__joints__0__spine={"bounds": [1e307, 1e308]}),
        ["body", "problem", "robot", "joints", 0, "spine"]),
    "r_min 1e-300": (
        body(robot__joints__0__r_min=1e-300),
        ["body", "problem", "robot", "joints", 0, "r_min"]),
    "points at pitch 1e-300": (
        body(workspace={"points": [[10.0, 0.0, 30.0]], "pitch": 1e-300}),
        ["body", "problem", "workspace", "pitch"]),
    "base position 1e308": (
        body(robot__base_position=[1e308, 0.0, 0.0]),
        ["body", "problem", "robot", "base_position", 0]),
    "gravity -1e308 with payload 1e308": (
        body(robot__gravity=[0.0, 0.0, -1e308], robot__payload=1e308),
        ["body", "problem", "robot", "payload"]),
    "built-in at pitch 1e-300": (
        body(workspace={"builtin": "mobile_platform", "pitch": 1e-300}),
        ["body", "problem", "workspace", "pitch"]),
    "population as a string": (
        {**body(), "population": "8"}, ["body", "population"]),
}  # fmt: skip


def post_job(service, payload: Any = None, headers: dict[str, str] = ALICE, **kw: Any):
    if payload is not None:
        kw["json"] = payload
    return httpx.post(f"{service.url}/v1/jobs", headers=headers, timeout=120, **kw)


def count(service) -> int:
    return httpx.get(f"{service.url}/v1/jobs", headers=ALICE, timeout=10).json()["count"]


@pytest.mark.parametrize("payload, where", REFUSED.values(), ids=REFUSED.keys())
def test_absurd_jobs_are_refused_at_submission(service, payload, where):
    before = count(service)
    r = post_job(service, payload)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    if isinstance(where, str):
        assert detail.startswith(where), detail
    else:
        assert any(e["loc"][: len(where)] == where for e in detail), detail
        assert len(r.content) < 4000  # an excerpt of the input, not the input
    assert count(service) == before


def test_huge_bodies_are_refused_before_parsing(service):
    junk = b"[" * (50 * 2**20)  # 50 MB
    r = post_job(service, content=junk, headers={**ALICE, "Content-Type": "application/json"})
    limit = {"detail": f"request body exceeds the limit of {8 * 2**20} bytes"}
    assert (r.status_code, r.json()) == (413, limit)
    # a million points, 25 MB (the JSON written out directly: encoding it is slow)
    one = json.dumps(body(workspace={"points": "P"}))
    points = ",".join(f"[{i % 100},{i // 100 % 100},{i // 10_000}]" for i in range(10**6))
    content = one.replace('"P"', f"[{points}]").encode()
    r = post_job(service, content=content, headers={**ALICE, "Content-Type": "application/json"})
    assert (r.status_code, r.json()) == (413, limit)
    r = post_job(service, content=junk, headers={"Content-Type": "application/json"})
    assert (r.status_code, r.json()) == (401, {"detail": "missing or invalid API token"})


def test_a_job_id_with_a_key_suffix_is_not_found(service):
    """A real job's id with a store key's suffix is not that job, nor a key of it: the id
    check refuses it (the job itself is found, so the 404 is the check's)."""
    r = post_job(service, body())
    assert r.status_code == 202, r.text
    jid = r.json()["id"]
    assert httpx.get(f"{service.url}/v1/jobs/{jid}", headers=ALICE, timeout=10).status_code == 200
    for suffix in (":events", ":res:0", ":spec", ":history", ":pending"):
        for tail in ("", "/result", "/events"):
            r = httpx.get(f"{service.url}/v1/jobs/{jid}{suffix}{tail}", headers=ALICE, timeout=10)
            assert (r.status_code, r.json()) == (404, {"detail": "job not found"})


def slabs(n: int, x: float, y: float) -> bytes:
    parts = [
        trimesh.creation.box(extents=(x, y, 0.5)).apply_translation((0, 0, 4.0 * i))
        for i in range(n)
    ]
    return trimesh.util.concatenate(parts).export(file_type="stl")


def upload(service, data: bytes, pitch: str, name: str = "part.stl") -> httpx.Response:
    return httpx.post(f"{service.url}/v1/workspaces", files={"file": (name, data)},
                      data={"pitch": pitch}, headers=ALICE, timeout=120)  # fmt: skip


class HealthProbe:
    """Polls /healthz from a thread while something else runs; its latencies in s."""

    def __init__(self, service):
        self.url = f"{service.url}/healthz"
        self.latencies: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        with httpx.Client(timeout=30) as c:
            while not self._stop.is_set():
                t0 = time.perf_counter()
                assert c.get(self.url).status_code == 200
                self.latencies.append(time.perf_counter() - t0)
                self._stop.wait(0.02)

    def __enter__(self) -> HealthProbe:
        self._thread.start()
        while not self.latencies:  # answering before the upload starts
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(30)


@pytest.mark.parametrize(
    "shape, detail",
    [((25, 4400, 4400), "grid too large"),  # the 15 KB file of 44 m slabs
     ((50, 4400, 4400), "grid too large"),
     ((25, 4400, 30), "no voxel centre lies inside the mesh")],  # the costliest under the caps
    ids=["25 slabs", "50 slabs", "25 slabs under the grid cap"],
)  # fmt: skip
def test_stacked_slabs_are_refused_while_healthz_answers(service, shape, detail):
    data = slabs(*shape)
    with HealthProbe(service) as probe:
        t0 = time.perf_counter()
        r = upload(service, data, "1")
        took = time.perf_counter() - t0
    assert r.status_code == 422 and detail in r.json()["detail"], r.text
    worst = max(probe.latencies)
    print(f"\n{shape}: {len(data)} bytes refused in {took:.2f} s; /healthz {len(probe.latencies)} "
          f"answers meanwhile, median {statistics.median(probe.latencies) * 1e3:.1f} ms, "
          f"max {worst * 1e3:.1f} ms")  # fmt: skip
    # the build ran in a build process: the API answered throughout (no wall-time bound
    # here, a ratio: the slowest /healthz is a small part of the build it overlapped). The
    # grids too large are refused before any build, so only the costly one has one to overlap
    if detail.startswith("no voxel centre"):
        assert took > 0.2, f"the build took only {took:.2f} s: nothing to overlap"
        assert len(probe.latencies) >= 5 and worst < took / 3


def test_a_binary_stl_whose_header_says_solid(service):
    mesh = trimesh.creation.box(extents=(30, 30, 30))
    tris = mesh.vertices[mesh.faces]
    records = b"".join(struct.pack("<12fH", 0, 0, 0, *t.ravel(), 0) for t in tris)
    data = (
        b"solid box, binary all the same".ljust(80, b" ") + struct.pack("<I", len(tris)) + records
    )
    r = upload(service, data, "3", name="box.stl")
    assert r.status_code == 201, r.text
    assert r.json()["n_targets"] == 1000
    r = upload(service, data[:-7], "3", name="box.stl")  # truncated
    assert r.status_code == 422 and "charset" not in r.text and "module" not in r.text, r.text


def test_every_worker_is_alive_and_a_valid_job_succeeds(service):
    """Runs after the rest of this module: nothing above took a worker down."""
    assert all(p.poll() is None for p in service.workers.values())
    assert service.api is not None and service.api.poll() is None
    ready = httpx.get(f"{service.url}/readyz", timeout=10).json()
    assert ready == {"redis": True, "workers": 2}
    r = post_job(service, body())
    assert r.status_code == 202, r.text
    jid = r.json()["id"]
    deadline = time.time() + 240
    while time.time() < deadline:
        job = httpx.get(f"{service.url}/v1/jobs/{jid}", headers=ALICE, timeout=10).json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.3)
    assert job["state"] == "succeeded", json.dumps(job)[:500]
    assert job["evaluations_done"] == 6
