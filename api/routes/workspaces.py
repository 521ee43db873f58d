"""Workspaces: upload a CAD or point file once (placed in the robot frame), preview it placed
anew, and refer to it from jobs by id."""

from __future__ import annotations

import json
from functools import partial
from typing import Annotated, Any, BinaryIO

import pydantic
from fastapi import APIRouter, File, Form, HTTPException, UploadFile, status
from fastapi.concurrency import run_in_threadpool
from fastapi.exceptions import RequestValidationError

from api.builds import BuildPool
from api.deps import BuildsDep, Owner, SettingsDep, StoreDep, WorkspaceId, is_id, over_quota
from api.schemas import (
    MAX_PREVIEW_FACES,
    UploadQuotaPublic,
    WorkspacePreview,
    WorkspacePreviewPublic,
    WorkspacePublic,
)
from core.problem import place_file
from core.spec import PLACEMENT_FIELDS, PlacementSpec, SurfaceSpec, WorkspaceSpec
from core.spec.workspace import surface_arguments
from core.workspace import DEFAULT_PITCH, FORMATS, Placement
from worker.errors import UploadQuotaExceeded, WorkspaceInUse
from worker.jobs import upload_placement
from worker.settings import Settings
from worker.store import JobStore

CHUNK = 1 << 20


def _too_large(limit: int) -> HTTPException:
    return HTTPException(
        status.HTTP_413_CONTENT_TOO_LARGE, f"upload exceeds the limit of {limit} bytes"
    )


# the whole request is capped (max_upload_bytes plus the form's framing) as it arrives, by
# api.guard's middleware; _read holds the file itself to max_upload_bytes
router = APIRouter(prefix="/v1/workspaces", tags=["workspaces"])


def _read(upload: BinaryIO, limit: int) -> bytes:
    chunks, size = [], 0
    while chunk := upload.read(CHUNK):
        size += len(chunk)
        if size > limit:
            raise _too_large(limit)
        chunks.append(chunk)
    return b"".join(chunks)


def _invalid(exc: pydantic.ValidationError, where: tuple[str, ...] = ("body",)) -> Exception:
    errors = exc.errors(include_url=False, include_context=False, include_input=False)
    return RequestValidationError([{**e, "loc": (*where, *e["loc"])} for e in errors])


def _form_list(name: str, text: str | None) -> Any:
    # a JSON list ("[0, 0, 90]", "[[1,0,0],...]") or bare comma-separated numbers ("0,0,90")
    if text is None or not text.strip():
        return None
    t = text.strip()
    try:
        return json.loads(t if t.startswith("[") else f"[{t}]")
    except ValueError:
        raise RequestValidationError(
            [
                {
                    "type": "json_invalid",
                    "loc": ("body", name),
                    "msg": f"{name} must be a JSON list of numbers, e.g. [0, 0, 90]",
                }
            ]
        ) from None


def _unprocessable(exc: ValueError) -> HTTPException:
    return HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc))


def _summary_and_file(
    store: JobStore, owner: str, wid: str
) -> tuple[dict[str, Any] | None, bytes | None]:
    return store.summary_and_file(owner, wid) if is_id(wid) else (None, None)


async def _place(
    builds: BuildPool,
    settings: Settings,
    owner: str,
    data: bytes,
    label: str,
    pitch: float,
    placement: Placement,
    sampling: SurfaceSpec | None,
    **preview: Any,
) -> tuple[Any, Any, dict[str, Any]]:
    """place_file in a build process (time and memory limits; the API stays responsive)
    within the service's target cap, sampling the surface when asked; a bad file is a 422."""
    try:
        return await builds.run(
            owner,
            place_file,
            data,
            label,
            pitch,
            placement,
            max_voxels=settings.max_targets,
            max_points=settings.max_targets,
            surface=None if sampling is None else surface_arguments(sampling),
            **preview,
        )
    except ValueError as exc:
        raise _unprocessable(exc) from exc


# what a preview adds for a view, never stored with an upload
VIEW_ONLY = ("base", "points", "normals", "directions", "mesh")


def _public(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in VIEW_ONLY}


ROTATION_HELP = (
    "3 intrinsic XYZ Euler angles in degrees, [x, y, z] (or 0,0,90), or a 3x3 matrix as JSON rows."
)
UNITS_HELP = "Unit of the file's numbers: mm, cm, m or in (default cm; a STEP file states its own)."


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    responses={
        413: {"description": "Upload too large"},
        422: {"description": "Bad file"},
        429: {"description": "The caller's stored uploads are at their quota"},
    },
)
async def create_workspace(
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    builds: BuildsDep,
    file: Annotated[
        UploadFile,
        File(
            description=f"A mesh ({', '.join(v for k, v in FORMATS.items() if k != 'csv')}; "
            "watertight, several bodies allowed) or a CSV point file (x,y,z per line)."
        ),
    ],
    pitch: Annotated[
        float, Form(gt=0, allow_inf_nan=False, description="Voxel edge, cm.")
    ] = DEFAULT_PITCH,
    units: Annotated[str | None, Form(description=UNITS_HELP)] = None,
    scale: Annotated[float, Form(allow_inf_nan=False, description="Factor after units.")] = 1.0,
    rotation: Annotated[str | None, Form(description=ROTATION_HELP)] = None,
    translation: Annotated[
        str | None, Form(description="cm after the rotation, [x, y, z] (or x,y,z).")
    ] = None,
    surface: Annotated[
        str | None,
        Form(
            description="Targets on the mesh's surface instead of voxels inside it: a job's "
            'workspace.surface block as JSON, e.g. {"spacing": 1} (a thin part that has no '
            "voxel at this pitch uploads so; give the block again in the job)."
        ),
    ] = None,
) -> WorkspacePublic:
    """Place the file in the robot frame (units, scale, rotation, translation: the same
    block as a job's workspace) and voxelise it: the targets are the centres of the cubes
    inside the placed mesh (a point file's points are the targets). Answers with the
    summary in the robot frame and hints where the size looks wrong."""
    # the request's threads only for the short reads and writes; the build is awaited
    data = await run_in_threadpool(_read, file.file, settings.max_upload_bytes)
    label = (file.filename or "upload")[:200]
    block: dict[str, Any] = {"units": units or None, "scale": scale}
    for name, text in (("rotation", rotation), ("translation", translation)):
        value = _form_list(name, text)
        if value is not None:
            block[name] = value
    try:
        placement = PlacementSpec.model_validate(block).placement()
    except pydantic.ValidationError as exc:
        raise _invalid(exc) from exc
    sampling = None
    if surface is not None and surface.strip():
        try:
            sampling = SurfaceSpec.model_validate_json(surface)
        except pydantic.ValidationError as exc:
            raise _invalid(exc, ("body", "surface")) from exc
    ws, _, summary = await _place(builds, settings, owner, data, label, pitch, placement, sampling)
    try:
        stored = await run_in_threadpool(
            partial(
                store.put_workspace,
                owner,
                ws,
                _public(summary),
                file=data,
                max_count=settings.max_uploads_per_owner,
                max_bytes=settings.max_upload_bytes_per_owner,
            )
        )
    except UploadQuotaExceeded as exc:
        raise over_quota(settings, str(exc)) from exc
    return WorkspacePublic(**stored)


@router.post(
    "/{workspace_id}/preview",
    responses={
        404: {"description": "Not found"},
        409: {"description": "Stored without its file"},
        422: {"description": "Bad placement or robot"},
    },
)
async def preview_workspace(
    workspace_id: WorkspaceId,
    body: WorkspacePreview,
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    builds: BuildsDep,
) -> WorkspacePreviewPublic:
    """The uploaded file placed as a job's workspace block would place it (a field left out
    takes the upload's), with the robot's base pose and reach when a robot is given, the
    hints in words, and up to `points` targets to draw. Nothing is stored."""
    summary, data = await run_in_threadpool(_summary_and_file, store, owner, workspace_id)
    if summary is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "workspace not found")
    if data is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT, "this workspace was stored without its file: upload it again"
        )
    given = body.model_dump(mode="json", exclude_unset=True, include={*PLACEMENT_FIELDS, "pitch"})
    if body.pitch is None:
        given.pop("pitch", None)
    if body.surface is not None:
        given["surface"] = body.surface.model_dump(mode="json", exclude_unset=True)
    try:
        block = WorkspaceSpec.model_validate(
            {**upload_placement(summary), **given, "id": workspace_id}
        )
    except pydantic.ValidationError as exc:
        raise _invalid(exc) from exc
    try:
        robot = body.robot.to_robot() if body.robot is not None else None
        placement = block.placement()
    except ValueError as exc:
        raise _unprocessable(exc) from exc
    _, _, info = await _place(
        builds,
        settings,
        owner,
        data,
        summary["source"],
        float(block.pitch),
        placement,
        block.surface,
        robot=robot,
        epsilon=body.epsilon,
        alpha=body.alpha,
        points=body.points,
        mesh=MAX_PREVIEW_FACES if body.mesh else 0,
    )
    return WorkspacePreviewPublic(id=workspace_id, **info)


@router.get("/{workspace_id}", responses={404: {"description": "Not found"}})
def read_workspace(
    workspace_id: WorkspaceId, owner: Owner, store: StoreDep, settings: SettingsDep
) -> WorkspacePublic:
    """The upload's summary, with the caller's quota use now."""
    summary = store.workspace_summary(owner, workspace_id) if is_id(workspace_id) else None
    if summary is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "workspace not found")
    return WorkspacePublic(**summary, quota=_quota(store, owner, settings))


@router.delete(
    "/{workspace_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses={
        404: {"description": "Not found"},
        409: {"description": "A queued or running job uses it"},
    },
)
def delete_workspace(workspace_id: WorkspaceId, owner: Owner, store: StoreDep) -> None:
    """Delete an upload (its file and targets), freeing its share of the caller's quota;
    refused while a queued or running job uses it. Finished jobs keep their results."""
    try:
        deleted = is_id(workspace_id) and store.delete_workspace(owner, workspace_id)
    except WorkspaceInUse as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, str(exc)) from exc
    if not deleted:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "workspace not found")


def _quota(store: JobStore, owner: str, settings: Settings) -> UploadQuotaPublic:
    uploads, used = store.upload_use(owner)
    return UploadQuotaPublic(
        uploads=uploads,
        max_uploads=settings.max_uploads_per_owner,
        bytes=used,
        max_bytes=settings.max_upload_bytes_per_owner,
    )
