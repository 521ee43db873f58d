"""``crdesign bench-service``: the service against the in-process run, on this machine.

Prints one JSON object: wall time of the mobile_platform fast run (population 100, 20
generations) in-process with a 2-process pool, through the service with 2 workers and with
1 worker (from POST to succeeded), the ratio service/in-process (target <= 1.25) and the
throughput ratio of 2 workers over 1 (target >= 1.7). All on this machine; with --rounds R
the medians of R rounds, each round's figures under "per_round".
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from api.client import Client, watch
from api.local import Service
from core.problems import builtin
from core.runner import LocalEvaluator, Run, Settings, run_local
from core.spec import ProblemSpec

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
        t0 = time.perf_counter()
        jid = client.call("POST", "/v1/jobs", json=body)["id"]
        job = watch(client, jid, quiet=True)
        dt = time.perf_counter() - t0
        if job["state"] != "succeeded":
            raise RuntimeError(f"benchmark job ended {job['state']}: {job.get('error')}")
        return dt
    finally:
        svc.stop()


def in_process_run(population: int, generations: int, seed: int) -> float:
    problem = builtin("mobile_platform")
    settings = Settings("eda", population, generations, seed, "fast")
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
) -> dict[str, Any]:
    """Each round runs the three configurations back to back; the ratios are taken within
    a round and their medians reported, so that a slow spell of a shared machine moves one
    round's figures, not the comparison."""
    if rounds < 1:
        raise ValueError("rounds must be at least 1")
    body = {
        "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json"),
        "algorithm": "eda", "population": population, "generations": generations,
        "seed": seed, "mode": "fast",
    }  # fmt: skip
    per_round = []
    for r in range(rounds):
        t_in = in_process_run(population, generations, seed)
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
        "population": population,
        "generations": generations,
        "worker_pool": pool,
        "rounds": rounds,
        **median,
        "per_round": per_round,
    }
