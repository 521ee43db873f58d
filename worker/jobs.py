"""Submitting a job, the part that is not HTTP: validate it whole, fill in its run settings,
and describe it for clients, before anything is stored or queued."""

from __future__ import annotations

from dataclasses import asdict, replace
from typing import Any

import numpy as np

from core.problem import check_feasible, hints, objective_kind, place_file
from core.run import Settings
from core.run.front_algorithms import DEFAULT_FRONT_ALGORITHM, engine_objective
from core.spec import (
    PLACEMENT_FIELDS,
    FileResolver,
    ProblemSpec,
    WorkspaceResolver,
    WorkspaceSpec,
)
from core.workspace import MAX_POINTS, MAX_VOXELS, Placement, Workspace
from worker.settings import Settings as ServiceSettings
from worker.store import JobStore

RUN_FIELDS = ("algorithm", "population", "generations", "seed", "mode")
# what a front job runs (core.run.front's default), shown as its algorithm
FRONT_ALGORITHM = DEFAULT_FRONT_ALGORITHM


def job_kind(spec: dict[str, Any], info: dict[str, Any] | None = None) -> str:
    """run (one best), front (objectives given) or counts (a joint-count range's parent)."""
    if (info or {}).get("kind") == "counts":
        return "counts"
    return "front" if spec.get("objectives") else "run"


def prepare(
    problem: ProblemSpec,
    given: dict[str, Any],
    resolver: WorkspaceResolver,
    limits: ServiceSettings,
    files: FileResolver | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """(run settings, job info) of a job, or ValueError with a user-facing message.

    given : the run settings the client chose (None or missing: the problem's or the
    defaults, as in-process); resolver : the caller's stored workspaces; files : the
    caller's uploaded files (for obstacles given by id). The run settings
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
    built = problem.to_problem(
        resolver=resolver, allow_paths=False, max_targets=limits.max_targets, files=files
    )
    objectives = given.get("objectives")
    if objectives:
        # as run_front runs it: its engine objective, and the front's lowest reachability
        built = replace(built, objective=engine_objective(objectives))
        if given.get("alpha") is not None:
            built = replace(built, alpha=float(given["alpha"]))
    check_work(run.population, run.generations, built.workspace.n_targets, limits)
    if not given.get("allow_infeasible"):
        check_feasible(built, "allow_infeasible: true")
    lo, hi = built.robot.bounds
    info = {
        "objective": built.objective,
        "unit": objective_kind(built.objective).unit,
        "variables": [
            {"name": n, "lower": float(a), "upper": float(b)}
            for n, a, b in zip(built.robot.names, lo, hi, strict=True)
        ],
        "n_targets": built.workspace.n_targets,
        # in words: a part of the wrong size, targets that no design reaches
        "warnings": hints(built.workspace, built.robot, epsilon=built.epsilon, alpha=built.alpha),
    }
    if objectives:
        info.update(kind="front", objectives=list(objectives), alpha=built.alpha)
    return asdict(run), info


def job_work(spec: dict[str, Any], info: dict[str, Any]) -> int:
    """A job's work, what it holds of its owner's compute budget: population x generations x
    targets (target evaluations)."""
    return int(spec["population"]) * int(spec["generations"]) * int(info.get("n_targets", 0))


def check_work(population: int, generations: int, targets: int, limits: ServiceSettings) -> None:
    """ValueError (a 422) for a job asking for more work than one job may."""
    work = population * generations * targets
    if limits.max_job_work and work > limits.max_job_work:
        raise ValueError(
            f"this job asks for {work:,} target evaluations (population {population} x "
            f"generations {generations} x {targets} targets), over the {limits.max_job_work:,} "
            "one job may: use a smaller population, fewer generations or a coarser pitch"
        )


def job_settings(spec: dict[str, Any]) -> Settings:
    """The run settings stored with a job by prepare()."""
    return Settings(**{k: spec[k] for k in RUN_FIELDS})


def upload_placement(summary: dict[str, Any]) -> dict[str, Any]:
    """The workspace-block fields (pitch, units, scale, rotation, translation) an upload
    was made with, from its stored summary."""
    placed = summary.get("placement") or {}
    out = {"pitch": summary["pitch"]}
    out.update({k: placed[k] for k in PLACEMENT_FIELDS if k in placed})
    return out


def with_upload_placement(block: WorkspaceSpec, summary: dict[str, Any]) -> WorkspaceSpec:
    """block (a workspace with an uploaded id) with every placement field and the pitch it
    leaves out taken from the upload's, so that what is stored with a job says in full how
    its file is placed."""
    given = block.model_dump(mode="json", exclude_unset=True)
    return WorkspaceSpec.model_validate({**upload_placement(summary), **given})


def stored_workspace(
    store: JobStore,
    wid: str,
    pitch: float,
    placement: Placement,
    *,
    owner: str | None = None,
    max_targets: int | None = None,
) -> tuple[Workspace, np.ndarray | None]:
    """(the targets of uploaded workspace wid placed and voxelised as given, the (K, 3)
    approach directions its point file gives them or None): a mesh's stored targets when
    that is how it was uploaded, else its file placed anew (place_file); a point file is
    always read anew, which is cheap and is where its directions are kept. owner : when
    given, someone else's workspace is not found. ValueError with a user-facing message."""
    summary = store.workspace_summary(owner, wid)
    ws = store.workspace(wid) if summary is not None else None
    if summary is None or ws is None:
        raise ValueError(f"workspace id {wid!r} not found")
    placed = summary.get("placement")
    same = Placement(**placed) if placed else Placement()
    data = store.workspace_file(wid)
    if data is None or (
        ws.kind == "mesh" and float(pitch) == float(ws.pitch) and placement == same
    ):
        return ws, None
    cap = max_targets
    ws, directions, _ = place_file(
        data,
        ws.source,
        float(pitch),
        placement,
        max_voxels=MAX_VOXELS if cap is None else cap,
        max_points=MAX_POINTS if cap is None else cap,
    )
    return ws, directions


def uploaded_file(store: JobStore, wid: str, owner: str | None = None) -> tuple[bytes, str]:
    """(bytes, name) of the file uploaded as workspace wid (an obstacle given by id); owner :
    when given, someone else's upload is not found. ValueError with a user-facing message."""
    summary, data = store.summary_and_file(owner, wid)
    if summary is None or data is None:
        raise ValueError(f"uploaded file id {wid!r} not found")
    return data, str(summary["source"])
