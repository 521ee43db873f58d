"""A job's design handed on (a succeeded job's, or a cancelled run's best so far): the robot
as CAD, the pose table, report.html, and runs side by side (compare)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Response, status

from api.deps import JobId, Owner, SettingsDep, StoreDep, is_id
from api.results import job_result
from api.schemas import ComparePublic
from core.handoff import write_poses_csv
from core.handoff.compare import comparison
from core.handoff.export import DEFAULT_FORMAT, DEFAULT_UNITS, FORMATS, HOME, Design, export_design
from core.run.report import write_report_files
from worker.jobs import job_kind
from worker.settings import Settings
from worker.store import JobStore

router = APIRouter(prefix="/v1/jobs", tags=["exports"])
compare_router = APIRouter(prefix="/v1/compare", tags=["exports"])
MAX_COMPARED = 8
MEDIA = {"step": "model/step", "stl": "model/stl", "glb": "model/gltf-binary", "obj": "model/obj"}
RESPONSES: dict[int | str, dict[str, Any]] = {
    404: {"description": "No such job of the caller's"},
    409: {
        "description": "The job has no result (not succeeded, nor a cancelled run's best so far)"
    },
}


def _result(
    store: JobStore, settings: Settings, owner: str, job_id: str, runs_only: bool = False
) -> dict[str, Any]:
    job = store.owned_job(owner, job_id) if is_id(job_id) else None
    if job is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "job not found")
    if runs_only and job_kind(job["spec"], job["info"]) != "run":
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            f"job {job_id} is a {job_kind(job['spec'], job['info'])} job; only runs (one best "
            "design each) compare: compare a range's count jobs",
        )
    return job_result(store, settings, job)


@router.get("/{job_id}/export", responses=RESPONSES, response_class=Response)
def export_job(
    job_id: JobId,
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    format: Annotated[str, Query(pattern="^(" + "|".join(FORMATS) + ")$")] = DEFAULT_FORMAT,
    units: Annotated[str, Query(pattern="^(mm|cm|m|in)$")] = DEFAULT_UNITS,
    pose: Annotated[str, Query(max_length=20, description="home or a target id")] = HOME,
    diameter: Annotated[float | None, Query(gt=0, le=1000, description="cm")] = None,
) -> Response:
    """The best design as a solid tube in one pose (as crdesign export writes it), in the
    frame of the workspace's own file, numbers in units."""
    result = _result(store, settings, owner, job_id)
    try:
        design = Design.from_result(result, f"job {job_id}'s result")
        with tempfile.TemporaryDirectory() as tmp:
            (f,) = export_design(design, Path(tmp), format, units, diameter, (pose,))
            body = Path(f["path"]).read_bytes()
            name = Path(f["path"]).name
    except ValueError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    except RuntimeError as exc:  # the STEP kernel (the cad extra) is not installed here
        raise HTTPException(status.HTTP_501_NOT_IMPLEMENTED, str(exc)) from exc
    disposition = f'attachment; filename="{name}"'
    return Response(body, media_type=MEDIA[format], headers={"Content-Disposition": disposition})


@router.get("/{job_id}/poses.csv", responses=RESPONSES, response_class=Response)
def job_poses(job_id: JobId, owner: Owner, store: StoreDep, settings: SettingsDep) -> Response:
    """The pose table of the best design (result's best.poses) as poses.csv."""
    result = _result(store, settings, owner, job_id)
    best = result.get("best") or result.get("best_infeasible") or {}
    if not best.get("poses"):
        raise HTTPException(status.HTTP_409_CONFLICT, "this job's result has no pose table")
    with tempfile.TemporaryDirectory() as tmp:
        body = write_poses_csv(best["poses"], Path(tmp) / "poses.csv").read_bytes()
    disposition = f'attachment; filename="job-{job_id}-poses.csv"'
    return Response(body, media_type="text/csv", headers={"Content-Disposition": disposition})


@router.get("/{job_id}/report.html", responses=RESPONSES, response_class=Response)
def job_report(job_id: JobId, owner: Owner, store: StoreDep, settings: SettingsDep) -> Response:
    """The run's report.html (self-contained: pictures inlined), as crdesign optimize writes
    it, drawn from the job's result."""
    result = _result(store, settings, owner, job_id)
    with tempfile.TemporaryDirectory() as tmp:
        body = (write_report_files(result, tmp) / "report.html").read_bytes()
    disposition = f'attachment; filename="job-{job_id}-report.html"'
    return Response(body, media_type="text/html", headers={"Content-Disposition": disposition})


@compare_router.get(
    "",
    responses={**RESPONSES, 422: {"description": "Fewer than 2, more than 8 or repeated jobs"}},
)
def compare_jobs(
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    job: Annotated[list[str], Query(description="2 to 8 of the caller's succeeded run jobs")],
) -> ComparePublic:
    """Succeeded jobs side by side, as ``crdesign compare`` tables run directories: the
    settings that differ, objective, reachability, feasibility, wall time, generations and
    each length, with each job's convergence curve (best objective per generation)."""
    if not 2 <= len(job) <= MAX_COMPARED or len(set(job)) != len(job):
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            f"give 2 to {MAX_COMPARED} different jobs (job=ID&job=ID...), got {len(job)}",
        )
    runs = [(jid, _result(store, settings, owner, jid, runs_only=True)) for jid in job]
    table = comparison(runs)
    curves = {
        jid: [(h["generation"], h["best_objective"]) for h in r["history"]] for jid, r in runs
    }
    return ComparePublic(**table, curves=curves)
