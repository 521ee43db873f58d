"""Operations over real processes: a full Redis refuses writes whole and the API says so
with 503; one owner's many jobs do not starve another owner's one."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import httpx
import pytest
import redis
import trimesh
from service_harness import ALICE, BOB, make_service
from support import running
from test_service import assert_matches_in_process, in_process, job_body, strip, submit, wait

from api.local import RedisServer, Service
from worker.states import FINAL
from worker.store import JobStore, P

pytestmark = pytest.mark.slow

FULL = {
    "detail": "the job store is full (Redis reached its maxmemory); nothing was written. "
    "Retry later: finished jobs expire, or ask the operator for more memory"
}
BOX = trimesh.creation.box(extents=(30, 30, 30)).export(file_type="stl")


@pytest.fixture(scope="module")
def small_redis(tmp_path_factory) -> Iterator[Service]:
    """The service on a redis-server started with a 24 MB maxmemory and noeviction."""
    svc = make_service(tmp_path_factory.mktemp("full"), n_workers=1)
    svc.redis = RedisServer(svc.dir / "redis", maxmemory="24mb")
    yield from running(svc)


def fill(r: redis.Redis, size: int, tag: str) -> list[str]:
    """Ballast keys of `size` bytes until Redis refuses one; their names."""
    names = []
    for i in range(100_000):
        try:
            r.set(f"ballast:{tag}:{i}", bytes([i % 251]) * size)
        except redis.OutOfMemoryError:
            return names
        names.append(f"ballast:{tag}:{i}")
    raise AssertionError("Redis never refused a write: is maxmemory set?")


def stored(r: redis.Redis) -> dict[str, set[bytes]]:
    """Every key of jobs, uploads and idempotency, and the job indexes' members."""
    return {
        "keys": {k for pat in ("job:*", "ws:*", "idem:*") for k in r.scan_iter(f"{P}{pat}")},
        "all": r.smembers(f"{P}jobs:all"), "active": r.smembers(f"{P}jobs:active"),
        "owner": set(r.zrange(f"{P}owner:alice:jobs", 0, -1)),
        "queue": set(r.lrange("crdesign", 0, -1)),
    }  # fmt: skip


def post_job(svc: Service, body: dict, key: str) -> httpx.Response:
    return httpx.post(f"{svc.url}/v1/jobs", json=body, timeout=30,
                      headers={**ALICE, "Idempotency-Key": key})  # fmt: skip


def test_a_full_redis_refuses_jobs_and_uploads_with_503_and_writes_nothing(small_redis):
    svc = small_redis
    r = redis.Redis.from_url(svc.redis.url)
    assert r.config_get("maxmemory")["maxmemory"] == str(24 * 2**20)
    assert r.config_get("maxmemory-policy")["maxmemory-policy"] == "noeviction"
    body = job_body(population=6, generations=2, seed=21)
    done = submit(svc, body)
    assert wait(svc, done["id"])["state"] == "succeeded"
    svc.kill_worker("w0")  # nothing but the requests below writes while Redis is full
    ballast = fill(r, 2**16, "big")
    assert len(ballast) > 10  # the limit, not an empty Redis, refused the write
    small = fill(r, 16, "small")  # full to the last bytes
    try:
        before = stored(r)
        post = post_job(svc, body, "full")
        assert (post.status_code, post.json()) == (503, FULL)
        assert post.headers["Retry-After"] == "10"
        up = httpx.post(f"{svc.url}/v1/workspaces", files={"file": ("box.stl", BOX)},
                        headers=ALICE, timeout=30)  # fmt: skip
        assert (up.status_code, up.json()) == (503, FULL)
        assert stored(r) == before  # nothing half-written
        # what is stored still reads
        got = httpx.get(f"{svc.url}/v1/jobs/{done['id']}", headers=ALICE, timeout=10)
        assert got.status_code == 200 and got.json()["state"] == "succeeded"
        listed = httpx.get(f"{svc.url}/v1/jobs", headers=ALICE, timeout=10).json()
        assert [j["id"] for j in listed["data"]] == [done["id"]]
    finally:
        ballast += small
        for k in range(0, len(ballast), 1000):
            r.delete(*ballast[k : k + 1000])
    # room again: the refused request's key creates the job, which runs to its end
    svc.start_worker("w0")
    again = submit(svc, body, headers={**ALICE, "Idempotency-Key": "full"})
    assert again["id"] != done["id"]
    assert_matches_in_process(svc, again["id"], body)


def test_workers_survive_a_full_redis_and_the_job_ends_as_in_process(small_redis):
    """Redis fills while a job runs (issue 24 finding 5: Celery's main process exited with
    "Unrecoverable error: OutOfMemoryError"): the worker stays up for 15 s of a full Redis
    (its consumer reconnects with backoff), and once Redis has room the job ends with the
    in-process result."""
    svc = small_redis
    r = redis.Redis.from_url(svc.redis.url)
    if "w0" not in svc.workers:
        svc.start_worker("w0")
    svc.wait_ready(1)
    body = job_body(population=8, generations=8, seed=23)
    jid = submit(svc, body)["id"]
    wait(svc, jid, until=(), predicate=lambda j: j["generation"] >= 1)
    ballast = fill(r, 2**16, "run")
    ballast += fill(r, 16, "run-small")
    exits = []
    try:
        t_end = time.monotonic() + 15
        while time.monotonic() < t_end:
            exits += [
                f"{n}: {p.returncode}" for n, p in svc.workers.items() if p.poll() is not None
            ]
            if exits:
                break
            time.sleep(0.25)
    finally:
        for k in range(0, len(ballast), 1000):
            r.delete(*ballast[k : k + 1000])
    log = (svc.logs / "w0.log").read_text()
    print(f"\nfull Redis for 15 s: worker exits {exits or 'none'}; 'Unrecoverable error' "
          f"{log.count('Unrecoverable error')} times in its log")  # fmt: skip
    assert not exits and "Unrecoverable error" not in log
    assert_matches_in_process(svc, jid, body)
    assert all(p.poll() is None for p in svc.workers.values())


@pytest.fixture(scope="module")
def service(tmp_path_factory) -> Iterator[Service]:
    yield from running(make_service(tmp_path_factory.mktemp("fair")))


def duration(svc: Service, jid: str) -> float:
    """Seconds from the job's creation to its end, as the store recorded them."""
    job = JobStore.from_url(svc.redis.url).job(jid)
    assert job is not None and job["state"] == "succeeded", job
    return float(job["updated_at"] - job["created_at"])


def test_one_owners_eight_jobs_do_not_starve_anothers_one(service):
    """Bob's job alone, then again behind 8 of Alice's: it takes under 3 times as long
    (plain FIFO dispatch would queue it behind all of Alice's first generations)."""
    small = job_body(population=16, generations=4, seed=31)
    solo = submit(service, small, headers=BOB)
    wait(service, solo["id"], headers=BOB)
    t_solo = duration(service, solo["id"])

    big = [job_body(population=16, generations=20, seed=40 + i) for i in range(8)]
    alice = [submit(service, b) for b in big]
    wait(service, alice[-1]["id"], predicate=lambda j: j["state"] == "running")
    shared = submit(service, small, headers=BOB)
    final = wait(service, shared["id"], headers=BOB)
    t_shared = duration(service, shared["id"])
    try:
        assert final["state"] == "succeeded"
        # Alice's jobs were all running the whole time, and all of them got work done
        states = [httpx.get(f"{service.url}/v1/jobs/{a['id']}", headers=ALICE,
                            timeout=10).json() for a in alice]  # fmt: skip
        assert all(s["state"] == "running" and s["evaluations_done"] > 0 for s in states)
        assert sum(s["evaluations_done"] for s in states) >= 64  # as much as Bob's job
        res = httpx.get(f"{service.url}/v1/jobs/{shared['id']}/result", headers=BOB,
                        timeout=30).json()  # fmt: skip
        assert strip(res["history"]) == strip(in_process(small)["history"])
        assert final["evaluations_done"] == 64
        load = os.getloadavg()[0]
        print(f"\nfair sharing: Bob's job alone {t_solo:.1f} s, behind Alice's 8 "
              f"{t_shared:.1f} s, ratio {t_shared / t_solo:.2f} (load {load:.1f})")  # fmt: skip
        assert t_shared < 3 * t_solo
    finally:
        for a in alice:
            httpx.post(f"{service.url}/v1/jobs/{a['id']}/cancel", headers=ALICE, timeout=10)
        for a in alice:
            assert wait(service, a["id"])["state"] in FINAL
