"""``crdesign soak``: the whole service under mixed load from three owners for a while, with
a fault injected every few minutes; prints one JSON object of what it saw.

Everything runs on this machine and on loopback (api.local.Service: redis-server, the API,
Celery workers), restarted as compose would restart them when they exit. The load:
- alice and bob submit small mobile_platform jobs (a few fixed specs, so each job's result
  can be compared with the in-process run of its spec) and follow each one's event stream;
- bob cancels every third job of his once it has recorded a generation and resumes it: the
  resumed job must end with the uninterrupted run's result;
- carol uploads a part, previews it placed, and deletes it again, over and over.
Faults, in turn: a worker's whole process group SIGKILLed, Redis restarted, the API
restarted. After the load stops, every job is waited for; the figures are whether every job
ended with its spec's in-process result (after a resume too), how long each fault took to
recover from (until the next evaluation was recorded anywhere, read from the workers'
counter; for the API, that includes its start: the soak waits for it to answer), whether any
process exited for good, the submissions' latency (each answered attempt's own time), and
the memory each minute: the API and the workers with their child processes (RSS), and
Redis's used memory (finished jobs are kept 5 minutes here, so it stays flat if their expiry
keeps up). Each job is judged as it ends, before it expires.
"""

from __future__ import annotations

import json
import random
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import psutil

from api.local import Service
from core.run import LocalEvaluator, Run, run_local
from core.spec import ProblemSpec
from worker.jobs import job_settings
from worker.metrics import KEY
from worker.states import FINAL

OWNERS = {
    "soak-alice-0123456789": "alice",
    "soak-bob-0123456789ab": "bob",
    "soak-carol-0123456789": "carol",
}
ALICE, BOB, CAROL = ({"Authorization": f"Bearer {t}"} for t in OWNERS)
FAULTS = ("worker killed", "redis restarted", "api restarted")


def _specs() -> list[dict[str, Any]]:
    problem = ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True)
    sizes = ((6, 3, 1), (8, 4, 2), (6, 5, 3), (10, 3, 4))  # population, generations, seed
    return [
        {
            "problem": problem,
            "algorithm": "eda",
            "population": pop,
            "generations": gens,
            "seed": seed,
            "mode": "fast",
        }
        for pop, gens, seed in sizes
    ]


def _reference(spec: dict[str, Any]) -> list[dict[str, Any]]:
    """The in-process run's history (without timings): what every job of spec must end with."""
    problem = ProblemSpec.model_validate(spec["problem"]).to_problem()
    with LocalEvaluator(problem, spec["mode"], workers=1) as ev:
        run = run_local(Run(problem, job_settings(spec)), ev)
    return [_timeless(h) for h in run.to_state()["history"]]


def _timeless(h: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in h.items() if k != "eval_seconds"}


class Soak:
    def __init__(self, svc: Service, minutes: float, fault_every: float, seed: int):
        self.svc, self.minutes, self.fault_every = svc, minutes, fault_every
        self.rng = random.Random(seed)
        self.specs = _specs()
        self.references = [_reference(s) for s in self.specs]
        self.jobs: list[dict[str, Any]] = []  # {id, headers, spec, resumed_from?}
        self.latency: list[float] = []
        self.errors: list[str] = []
        self.faults: list[dict[str, Any]] = []
        self.restarts: list[str] = []
        self.uploads = 0
        self.streams = 0
        self.last_call_s = 0.0
        self.lock = threading.Lock()
        self.stop = threading.Event()

    # ------------------------------------------------------------------ HTTP, ridden out
    def call(self, method: str, path: str, headers: dict[str, str], **kw: Any) -> Any:
        """One call, retried through faults (503, refused connections) for up to 90 s."""
        deadline = time.monotonic() + 90
        while True:
            t = time.perf_counter()
            try:
                r = httpx.request(method, self.svc.url + path, headers=headers, timeout=30, **kw)
                self.last_call_s = time.perf_counter() - t  # the answered attempt's own time
                if r.status_code < 500 and r.status_code != 429:
                    return r
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"{method} {path} did not succeed in 90 s")
            time.sleep(0.5)

    def submit(self, headers: dict[str, str], k: int) -> dict[str, Any] | None:
        r = self.call("POST", "/v1/jobs", headers, json=self.specs[k])
        if r.status_code != 202:
            self.errors.append(f"submit: {r.status_code} {r.text[:200]}")
            return None
        self.latency.append(self.last_call_s)
        job = {"id": r.json()["id"], "headers": headers, "spec": k}
        with self.lock:
            self.jobs.append(job)
        return job

    def follow(self, job: dict[str, Any]) -> None:
        """Read the job's event stream to its end (resuming after faults)."""
        last = "0-0"
        deadline = time.monotonic() + 600
        while time.monotonic() < deadline:
            try:
                url = f"{self.svc.url}/v1/jobs/{job['id']}/events"
                headers = {**job["headers"], "Last-Event-ID": last}
                timeout = httpx.Timeout(30, read=60)
                with httpx.stream("GET", url, headers=headers, timeout=timeout) as r:
                    if r.status_code != 200:
                        time.sleep(1)
                        continue
                    self.streams += 1
                    for line in r.iter_lines():
                        if line.startswith("id:"):
                            last = line[3:].strip()
                        if (
                            line.startswith("data:")
                            and '"state"' in line
                            and any(f'"{s}"' in line for s in FINAL)
                        ):
                            return
            except httpx.HTTPError:
                time.sleep(1)

    # ------------------------------------------------------------------ the owners
    def submitter(self, headers: dict[str, str], cancels: bool) -> None:
        n = 0
        while not self.stop.is_set():
            job = self.submit(headers, self.rng.randrange(len(self.specs)))
            n += 1
            if job is None:
                time.sleep(2)
                continue
            if cancels and n % 3 == 0:
                self.cancel_and_resume(job)
            else:
                self.follow(job)
            self.check(job)

    def cancel_and_resume(self, job: dict[str, Any]) -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            j = self.call("GET", f"/v1/jobs/{job['id']}", job["headers"]).json()
            if j["generation"] >= 1 or j["state"] in FINAL:
                break
            time.sleep(0.3)
        r = self.call("POST", f"/v1/jobs/{job['id']}/cancel", job["headers"])
        if r.status_code != 202:  # it finished first: nothing to resume
            return
        job["cancelled"] = True
        self.check(job)
        for _ in range(120):
            r = self.call("POST", f"/v1/jobs/{job['id']}/resume", job["headers"])
            if r.status_code == 202:
                again = {
                    "id": r.json()["id"],
                    "headers": job["headers"],
                    "spec": job["spec"],
                    "resumed_from": job["id"],
                }
                with self.lock:
                    self.jobs.append(again)
                self.follow(again)
                self.check(again)
                return
            time.sleep(1)  # 409 while its best so far is being certified
        self.errors.append(f"resume of {job['id']} never accepted: {r.text[:200]}")

    def uploader(self) -> None:
        import trimesh

        while not self.stop.is_set():
            size = self.rng.uniform(10, 30)
            stl = trimesh.creation.box(extents=(size, size, size)).export(file_type="stl")
            r = self.call("POST", "/v1/workspaces", CAROL, files={"file": ("part.stl", stl)})
            if r.status_code != 201:
                self.errors.append(f"upload: {r.status_code} {r.text[:200]}")
                time.sleep(2)
                continue
            wid = r.json()["id"]
            self.call("POST", f"/v1/workspaces/{wid}/preview", CAROL, json={"pitch": 3.0})
            d = self.call("DELETE", f"/v1/workspaces/{wid}", CAROL)
            if d.status_code != 204:
                self.errors.append(f"delete upload: {d.status_code} {d.text[:200]}")
            self.uploads += 1
            time.sleep(1)

    # ------------------------------------------------------------------ faults, memory
    def svc_redis(self) -> Any:
        import redis

        return redis.Redis.from_url(self.svc.redis.url, socket_timeout=5)

    def inject(self, kind: str) -> None:
        t = time.monotonic()
        before = self.evaluations()
        if kind == "worker killed":  # and started again, as compose restarts it
            name = self.rng.choice(sorted(self.svc.workers))
            self.svc.kill_worker(name)
            self.svc.start_worker(name)
        elif kind == "redis restarted":
            self.svc.redis.restart()
        else:
            self.svc.stop_api()
            time.sleep(1)
            self.svc.start_api()
        recovered = None
        while time.monotonic() - t < 300:
            self.restarts += self.svc.supervise()
            now = self.evaluations()  # more than before, or any after a Redis that lost them
            if now > before or 0 < now < before:
                recovered = time.monotonic() - t
                break
            time.sleep(0.2)
        took = None if recovered is None else round(recovered, 2)
        self.faults.append({"fault": kind, "at_s": round(t - self.t0, 1), "recovered_s": took})

    def evaluations(self) -> int:
        """Evaluations recorded in the store so far, over every job (the workers' counter
        in the metrics hash: one read, however many jobs the store holds; -1 while Redis
        does not answer)."""
        try:
            return int(self.svc_redis().hget(KEY, "evaluations") or 0)
        except Exception:
            return -1

    def memory(self) -> dict[str, float]:
        def rss(pid: int) -> float:
            try:
                p = psutil.Process(pid)
                return sum(c.memory_info().rss for c in [p, *p.children(recursive=True)]) / 2**20
            except psutil.Error:
                return 0.0

        out = {"api_mib": rss(self.svc.api.pid) if self.svc.api else 0.0}
        out["workers_mib"] = sum(rss(p.pid) for p in self.svc.workers.values())
        try:
            out["redis_used_mib"] = int(self.svc_redis().info("memory")["used_memory"]) / 2**20
        except Exception:
            out["redis_used_mib"] = -1.0
        return {k: round(v, 1) for k, v in out.items()}

    # ------------------------------------------------------------------ the whole soak
    def run(self) -> dict[str, Any]:
        self.t0 = time.monotonic()
        memory = [{"at_s": 0.0, **self.memory()}]
        threads = [
            threading.Thread(target=self.submitter, args=(ALICE, False), daemon=True),
            threading.Thread(target=self.submitter, args=(BOB, True), daemon=True),
            threading.Thread(target=self.uploader, daemon=True),
        ]
        for t in threads:
            t.start()
        end = self.t0 + 60 * self.minutes
        next_fault, k = self.t0 + self.fault_every, 0
        next_sample = self.t0 + 60
        while time.monotonic() < end:
            self.restarts += self.svc.supervise()
            now = time.monotonic()
            if now >= next_fault:
                self.inject(FAULTS[k % len(FAULTS)])
                k += 1
                next_fault = time.monotonic() + self.fault_every
            if now >= next_sample:
                memory.append({"at_s": round(now - self.t0, 1), **self.memory()})
                done = (now - self.t0) / 60
                _log(
                    f"{done:.1f} min: {len(self.jobs)} jobs, {len(self.faults)} faults, "
                    f"{memory[-1]}"
                )
                next_sample = now + 60
            time.sleep(0.5)
        self.stop.set()
        for t in threads:
            t.join(600)
        return self.verdict(memory)

    def check(self, job: dict[str, Any]) -> None:
        """Wait for the job to end and judge it (its state, and a succeeded job's history
        against its spec's in-process run), while it is still kept: a finished job expires
        after the retention time, which the soak sets short so that Redis's memory stays
        flat."""
        deadline = time.monotonic() + 300
        while True:
            r = self.call("GET", f"/v1/jobs/{job['id']}", job["headers"])
            j: dict[str, Any] = (
                r.json() if r.status_code == 200 else {"state": "expired before it was judged"}
            )
            if j["state"] not in ("queued", "running") or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        job["state"] = j["state"]
        if job["state"] == "succeeded":
            job["ok"] = [_timeless(h) for h in j["history"]] == self.references[job["spec"]]
        else:  # a cancel's is the soak's own doing; any other end is wrong
            job["ok"] = job["state"] == "cancelled" and bool(job.get("cancelled"))

    def verdict(self, memory: list[dict[str, Any]]) -> dict[str, Any]:
        for job in self.jobs:
            if "state" not in job:
                self.check(job)
        ended: dict[str, int] = {}
        for job in self.jobs:
            ended[job["state"]] = ended.get(job["state"], 0) + 1
        unfinished = [j["id"] for j in self.jobs if j["state"] not in FINAL]
        mismatched = [j["id"] for j in self.jobs if j["state"] in FINAL and not j["ok"]]
        alive = {name: p.poll() is None for name, p in self.svc.workers.items()}
        alive["api"] = self.svc.api is not None and self.svc.api.poll() is None
        alive["redis"] = self.svc.redis.proc is not None and self.svc.redis.proc.poll() is None
        lat = sorted(self.latency)
        return {
            "minutes": self.minutes,
            "jobs": len(self.jobs),
            "resumed": sum(1 for j in self.jobs if j.get("resumed_from")),
            "ended": ended,
            "identical_results": not mismatched and not unfinished,
            "mismatched": mismatched,
            "unfinished": unfinished,
            "faults": self.faults,
            "restarted_by_supervisor": self.restarts,
            "all_alive_at_the_end": all(alive.values()),
            "alive": alive,
            "uploads_made_and_deleted": self.uploads,
            "streams_opened": self.streams,
            "submit_p50_ms": round(1000 * statistics.median(lat), 1) if lat else None,
            "submit_p99_ms": round(1000 * lat[int(0.99 * (len(lat) - 1))], 1) if lat else None,
            "memory": memory,
            "errors": self.errors[:20],
        }


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def soak(
    minutes: float = 30.0, workers: int = 2, fault_every: float = 180.0, seed: int = 0
) -> dict[str, Any]:
    """Run the soak (see the module docstring) and return its figures."""
    with tempfile.TemporaryDirectory() as tmp:
        tokens = Path(tmp) / "tokens.json"
        tokens.write_text(json.dumps(OWNERS))
        # finished jobs kept 5 minutes: Redis holds what the soak's last minutes made, and its
        # memory stays flat if expiry keeps up
        limits = {"CRDESIGN_MAX_JOBS_PER_OWNER": "10", "CRDESIGN_RETENTION_DAYS": str(300 / 86400)}
        svc = Service(Path(tmp), workers, tokens_file=tokens, extra_env=limits)
        _log("starting redis-server, the API and the workers")
        svc.start()
        try:
            _log(f"computing the in-process references; then {minutes:g} min of load")
            return Soak(svc, minutes, fault_every, seed).run()
        finally:
            svc.stop(grace=5)
            svc.redis.stop()
