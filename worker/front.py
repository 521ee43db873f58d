"""A front job: several objectives, one front (core.run.front), run whole by one worker
process, generation after generation, with progress written to the store as it goes.

Not spread over the pool like a single-objective job: the front algorithm (pymoo's, jobs.
FRONT_ALGORITHM) lives in the process that runs the job. The job's progress, events and
cancellation work as for any job (the front's size and hypervolume in each generation's
event). The run's state (core.run.front.front_state: its evaluations and history, JSON) is
saved in the store as a single run's is, after its first and last generations and every few
seconds between (core.run.front.StateSaver): a front job whose process was lost (the
watchdog's ``restart_lost``) goes on from its last saved generation, and a cancelled or
succeeded front job can be resumed or run longer (POST /v1/jobs/{id}/resume: a new job whose
info names it in resumed_from). pymoo's search is replayed over the saved evaluations, so
each ends with the front of one uninterrupted run of the same seed.
"""

from __future__ import annotations

import logging
import time
import uuid
from dataclasses import replace
from typing import Any

import redis

from core.problem import Problem
from core.run.front import FrontRun, StateSaver, front_dict, objectives_meta, run_front
from worker.jobs import FRONT_ALGORITHM, job_settings
from worker.settings import Settings as ServiceSettings
from worker.states import FINAL
from worker.store import JobStore

log = logging.getLogger("crdesign.front")


class _Stopped(Exception):
    """The job was cancelled, or handed to another run, between two generations."""


def front_problem(problem: Problem, spec: dict[str, Any]) -> Problem:
    """The job's problem with the front's lowest reachability (alpha) when the job gives it."""
    if spec.get("alpha") is not None:
        problem = replace(problem, alpha=float(spec["alpha"]))
    return problem


def front_so_far(r: FrontRun) -> list[dict[str, Any]]:
    """The front after a generation, for a live view: each point's objectives, lengths and
    reachability (feasible, so exact), sorted by the first objective; the result certifies
    the final one."""
    first, names = r.objectives[0], r.problem.robot.names
    return [
        {
            "objectives": r.values[i],
            "x": r.records[i].x,
            "lengths": dict(zip(names, r.records[i].x, strict=True)),
            "reachability": r.records[i].reachability,
        }
        for i in sorted(r.front, key=lambda i: r.values[i][first])
    ]


def run_front_job(store: JobStore, jid: str, problem_of: Any) -> None:
    """Run front job jid to its end, unless another process has started it (a no-op then).

    problem_of(jid, spec) builds the job's Problem (engine.job_problem). Raises Redis's
    errors (the caller retries); any other error fails the job with it."""
    job = store.job(jid)
    if job is None or job["state"] != "queued":
        return
    token = uuid.uuid4().hex
    now = repr(time.time())
    if not store.commit(
        jid,
        job["owner"],
        ("state", "queued"),
        fields={
            "state": "running",
            "generation": 0,
            "generation_started": now,
            "progress_at": now,
            "front_run": token,
            "front_size": 0,
            "evaluations_done": 0,
        },
        events=[("state", {"state": "running", "generation": 0})],
    ):
        return
    spec = job["spec"]
    settings = job_settings(spec)
    meta = objectives_meta(spec["objectives"])
    try:
        problem = front_problem(problem_of(jid, spec), spec)
        # its own saved run (its process was lost), else the one it resumes, else none
        source = job["info"].get("resumed_from")
        saved = store.saved_run(jid) or (store.saved_run(source) if source else None)
        if saved is None and source:
            raise ValueError(
                f"the saved state of job {source}, which this job resumes, has expired"
            )

        save = StateSaver(lambda state: store.save_run(jid, state), settings.generations)

        def on_generation(r: FrontRun) -> None:
            g = len(r.history) - 1
            event = {
                "generation": g,
                "front_size": len(r.front),
                "hypervolume": r.history[-1]["hypervolume"],
                "evaluations_done": len(r.records),
                "objectives": meta,
                "front": front_so_far(r),
            }
            at = repr(time.time())
            ok = store.commit(
                jid,
                job["owner"],
                ("front_run", token),
                fields={
                    "generation": g + 1,
                    "evaluations_done": len(r.records),
                    "front_size": len(r.front),
                    "progress_at": at,
                    "generation_started": at,
                },
                events=[("generation", event)],
            )
            if not ok:  # cancelled (a final state), or restarted elsewhere
                raise _Stopped
            save(r)

        result = run_front(
            problem,
            list(spec["objectives"]),
            population=settings.population,
            generations=settings.generations,
            seed=settings.seed,
            mode=settings.mode,
            workers=1,
            on_generation=on_generation,
            algorithm=FRONT_ALGORITHM,
            saved=saved,
        )
        d = front_dict(result)
    except _Stopped:
        log.info("front job %s stopped (%s)", jid, store.state(jid))
        return
    except redis.RedisError:
        raise
    except Exception as exc:  # a bug or bad data fails the job with its reason
        log.exception("front job %s failed", jid)
        if store.field(jid, "front_run") == token:
            error = f"{type(exc).__name__}: {exc}"
            store.transition(
                jid, [("state", {"state": "failed", "error": error})], state="failed", error=error
            )
        return
    if store.field(jid, "front_run") != token:
        return  # restarted elsewhere meanwhile: that run ends the job
    store.transition(
        jid,
        [("state", {"state": "succeeded", "front_size": len(d["front"])})],
        result=d,
        state="succeeded",
        generation=settings.generations,
        front_size=len(d["front"]),
    )


def restart_lost(store: JobStore, job: dict[str, Any], settings: ServiceSettings) -> bool:
    """A running front job without progress for stall_seconds (its process was lost: its
    message is acknowledged when it starts, so the broker does not send it again) is put
    back in the queue to go on from its last saved generation; whether it was."""
    if job["state"] in FINAL or job["state"] == "queued":
        return False
    if time.time() - store.progress_at(job["id"]) <= settings.stall_seconds:
        return False
    return store.commit(
        job["id"],
        job["owner"],
        ("state", "running"),
        fields={"state": "queued", "front_run": "", "progress_at": repr(time.time())},
        events=[("state", {"state": "queued", "restarted": True})],
    )
