"""``crdesign bench-service``: the service against the in-process run, on this machine.

Prints one JSON object: wall time of the mobile_platform fast run (population 100, 20
generations, the default algorithm unless --algorithm says otherwise) in-process with a
2-process pool, through the service with 2 workers and with
1 worker (from POST to succeeded; each warmed by a small job first, as the in-process pool is
warmed by a small run), the ratio service/in-process (target <= 1.25) and the
throughput ratio of 2 workers over 1 (target >= 1.7). All on this machine; with --rounds R
the medians of R rounds, each round's figures under "per_round".

With --memory it measures instead the Redis memory one finished job takes (``memory``):
a real run through the service, each of the job's keys sized with MEMORY USAGE, before and
after the end-of-job compaction, and how many such jobs a 1 GiB Redis holds.
"""

from __future__ import annotations

import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import redis

from api.client import Client, watch
from api.local import Service
from core.optim import DEFAULT_ALGORITHM
from core.problem.builtins import builtin
from core.run import LocalEvaluator, Run, Settings, run_local
from core.spec import ProblemSpec
from worker.states import FINAL
from worker.store import P

TOKEN = "bench-token-0123456789"


def _log(msg: str) -> None:
    print(f"[bench-service] {msg}", file=sys.stderr, flush=True)


def service_run(workdir: Path, workers: int, body: dict[str, Any], pool: str) -> float:
    svc = Service(workdir, workers, tokens={TOKEN: "bench"})
    svc.pool = pool
    svc.start()
    try:
        # the client waits on the job's event stream as `crdesign submit --watch` does:
        # polling would take CPU from the workers on a 2-core machine
        client = Client(svc.url, TOKEN)
        # warm, as the in-process run's pool is: a worker says it is ready before its pool
        # process has loaded its kernels, so a small job first
        warm = {**body, "algorithm": "eda", "population": 4, "generations": 1}
        watch(client, client.call("POST", "/v1/jobs", json=warm)["id"], quiet=True)
        t0 = time.perf_counter()
        jid = client.call("POST", "/v1/jobs", json=body)["id"]
        job = watch(client, jid, quiet=True)
        dt = time.perf_counter() - t0
        if job["state"] != "succeeded":
            raise RuntimeError(f"benchmark job ended {job['state']}: {job.get('error')}")
        return dt
    finally:
        svc.stop()


def in_process_run(population: int, generations: int, seed: int, algorithm: str) -> float:
    problem = builtin("mobile_platform")
    settings = Settings(algorithm, population, generations, seed, "fast")
    with LocalEvaluator(problem, "fast", workers=2) as ev:
        run_local(Run(problem, Settings("eda", 4, 1, seed, "fast")), ev)  # warm the pool
        t0 = time.perf_counter()
        run_local(Run(problem, settings), ev)
        return time.perf_counter() - t0


def run(
    population: int = 100,
    generations: int = 20,
    seed: int = 0,
    pool: str = "prefork",
    rounds: int = 1,
    algorithm: str = DEFAULT_ALGORITHM,
) -> dict[str, Any]:
    """Each round runs the three configurations back to back; the ratios are taken within
    a round and their medians reported, so that a slow spell of a shared machine moves one
    round's figures, not the comparison."""
    if rounds < 1:
        raise ValueError("rounds must be at least 1")
    body = {
        "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json"),
        "algorithm": algorithm,
        "population": population,
        "generations": generations,
        "seed": seed,
        "mode": "fast",
    }
    per_round = []
    for r in range(rounds):
        t_in = in_process_run(population, generations, seed, algorithm)
        _log(f"round {r + 1}/{rounds}: in-process, 2 processes: {t_in:.1f} s")
        with tempfile.TemporaryDirectory() as tmp:
            t2 = service_run(Path(tmp) / "w2", 2, body, pool)
            _log(f"round {r + 1}/{rounds}: service, 2 workers: {t2:.1f} s")
            t1 = service_run(Path(tmp) / "w1", 1, body, pool)
            _log(f"round {r + 1}/{rounds}: service, 1 worker: {t1:.1f} s")
        per_round.append(
            {
                "in_process_2_procs_s": t_in,
                "service_2_workers_s": t2,
                "service_1_worker_s": t1,
                "service_over_in_process": t2 / t_in,
                "throughput_2_over_1": t1 / t2,
            }
        )
    median = {k: statistics.median(d[k] for d in per_round) for k in per_round[0]}
    return {
        "problem": "mobile_platform",
        "algorithm": algorithm,
        "population": population,
        "generations": generations,
        "worker_pool": pool,
        "rounds": rounds,
        **median,
        "per_round": per_round,
    }


GIB = 2**30
# what the end of a job deletes: each generation's designs and evaluations, the run state
# and the messages still waiting
_PER_GENERATION = re.compile(r":(pop|res):(\d+)$")


def _sizes(r: Any, jid: str) -> dict[str, int]:
    """Bytes of each of the job's keys (MEMORY USAGE, every element counted: SAMPLES 0)."""
    base = f"{P}job:{jid}"
    out = {}
    for key in r.scan_iter(f"{base}*", count=1000):
        size = r.memory_usage(key, samples=0)
        if size is not None:  # it may have gone between SCAN and MEMORY USAGE
            out[key.decode()[len(base) :] or "status"] = int(size)
    return out


def memory(
    population: int = 100, generations: int = 20, seed: int = 0, workers: int = 2
) -> dict[str, Any]:
    """Redis bytes per finished mobile_platform job (fast mode), through the service.

    While the job runs, its keys are sized every 0.2 s; the last sample before its end has
    every generation's designs and all but the last generation's evaluations (the last
    one's are counted as the mean of the others). Before compaction is what the finished job
    keeps plus what its end deletes (designs, evaluations, run state); after is what it
    keeps (status, history, events, result) sized once it has finished. used_memory_delta is
    INFO's used_memory after the job less before it (its index entries included), the
    baseline taken after a small job, so that connections, scripts and queues exist.
    """
    body = {
        "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json"),
        "algorithm": "eda",
        "population": population,
        "generations": generations,
        "seed": seed,
        "mode": "fast",
    }
    with tempfile.TemporaryDirectory() as tmp:
        svc = Service(Path(tmp), workers, tokens={TOKEN: "bench"})
        svc.start()
        try:
            # redis-py's reply types are unions of every reply type: typed loosely here
            r: Any = redis.Redis.from_url(svc.redis.url)
            client = Client(svc.url, TOKEN)
            # a small job first: connections, scripts and queues exist before the baseline
            warm = client.call("POST", "/v1/jobs", json={**body, "population": 4, "generations": 1})
            watch(client, warm["id"], quiet=True)
            time.sleep(1.0)
            r.memory_purge()
            used_before = int(r.info("memory")["used_memory"])
            jid = client.call("POST", "/v1/jobs", json=body)["id"]
            last: dict[str, int] = {}
            stop = threading.Event()

            def sample() -> None:
                nonlocal last
                while not stop.wait(0.2):
                    sizes = _sizes(r, jid)
                    state = r.hget(f"{P}job:{jid}", "state")
                    if state is not None and state.decode() not in FINAL:
                        last = sizes

            sampler = threading.Thread(target=sample, daemon=True)
            sampler.start()
            job = watch(client, jid, quiet=True)
            stop.set()
            sampler.join()
            if job["state"] != "succeeded":
                raise RuntimeError(f"memory job ended {job['state']}: {job.get('error')}")
            after = _sizes(r, jid)
            time.sleep(1.0)  # the workers' last acknowledgements
            r.memory_purge()
            used_after = int(r.info("memory")["used_memory"])
            ttl_days = r.ttl(f"{P}job:{jid}") / 86400
        finally:
            svc.stop()
    kinds: dict[str, dict[int, int]] = {"pop": {}, "res": {}}
    for key, size in last.items():
        m = _PER_GENERATION.search(key)
        if m:
            kinds[m[1]][int(m[2])] = size
    if sorted(kinds["pop"]) != list(range(generations)):
        raise RuntimeError(f"no sample of the last generation: designs of {sorted(kinds['pop'])}")
    res = kinds["res"]
    complete = [res[g] for g in range(generations - 1) if g in res]
    res_mean = statistics.mean(complete) if complete else 0
    deleted = sum(kinds["pop"].values()) + res_mean * generations + last.get(":run", 0)
    kept = sum(after.values())
    delta = used_after - used_before
    per_generation = {"designs": statistics.mean(kinds["pop"].values()), "evaluations": res_mean}
    overhead = max(0, delta - kept)  # index entries, allocator rounding
    return {
        "problem": "mobile_platform",
        "population": population,
        "generations": generations,
        "keys_after": after,
        "per_generation_bytes": per_generation,
        "run_state_bytes": last.get(":run", 0),
        "before_compaction_bytes": round(kept + deleted),
        "after_compaction_bytes": kept,
        "used_memory_delta_bytes": delta,
        "retention_days_left": round(ttl_days, 3),
        "jobs_per_gib": int((GIB - used_before) // (kept + overhead)),
        "jobs_per_gib_uncompacted": int((GIB - used_before) // (kept + deleted + overhead)),
    }
