"""Submitting a job, the part that is not HTTP: validate it whole, fill in its run settings,
and describe it for clients, before anything is stored or queued."""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

from core.objectives import objective_kind
from core.runner import Settings
from core.spec import ProblemSpec, WorkspaceResolver
from worker.settings import Settings as ServiceSettings

RUN_FIELDS = ("algorithm", "population", "generations", "seed", "mode")


def prepare(
    problem: ProblemSpec,
    given: dict[str, Any],
    resolver: WorkspaceResolver,
    limits: ServiceSettings,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run settings, job info) of a job, or ValueError with a user-facing message.

    given : the run settings the client chose (None or missing: the problem's or the
    defaults, as in-process); resolver : the caller's stored workspaces. The run settings
    are stored with the job, so every worker runs exactly what was validated here; the info
    (objective, its unit, the design variables and their bounds) is what a client shows.
    """
    run = Settings.for_problem(problem, **{k: given.get(k) for k in RUN_FIELDS})
    for name, value, cap in (
        ("population", run.population, limits.max_population),
        ("generations", run.generations, limits.max_generations),
    ):
        if value > cap:
            raise ValueError(f"{name} {value} exceeds the limit of {cap}")
    # the workspace a worker will build: anything it would refuse is refused now
    built = problem.to_problem(resolver=resolver, allow_paths=False, max_targets=limits.max_targets)
    lo, hi = built.robot.bounds
    info = {
        "objective": built.objective,
        "unit": objective_kind(built.objective).unit,
        "variables": [
            {"name": n, "lower": float(a), "upper": float(b)}
            for n, a, b in zip(built.robot.names, lo, hi, strict=True)
        ],
        "n_targets": built.workspace.n_targets,
    }
    return asdict(run), info


def job_settings(spec: dict[str, Any]) -> Settings:
    """The run settings stored with a job by prepare()."""
    return Settings(**{k: spec[k] for k in RUN_FIELDS})
