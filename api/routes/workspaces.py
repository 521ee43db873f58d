"""Workspaces: upload a watertight STL once, refer to it from jobs by id."""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Annotated, Any, BinaryIO

from fastapi import APIRouter, File, Form, HTTPException, Request, Response, UploadFile, status
from fastapi.routing import APIRoute
from starlette.types import Message

from api.deps import Owner, SettingsDep, StoreDep, get_settings
from api.schemas import WorkspacePublic
from core.workspace import DEFAULT_PITCH, Workspace

CHUNK = 1 << 20
FORM_OVERHEAD = 64 * 1024  # multipart boundaries, part headers and the pitch field


def _too_large(limit: int) -> HTTPException:
    return HTTPException(
        status.HTTP_413_CONTENT_TOO_LARGE, f"upload exceeds the limit of {limit} bytes"
    )


class _UploadLimitRoute(APIRoute):
    """Counts request body bytes as they arrive and refuses the request once they pass the
    upload limit (plus the form's framing), before the multipart parser has spooled the
    whole body to disk; a declared Content-Length over it is refused before reading."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def limited(request: Request) -> Response:
            limit = get_settings(request).max_upload_bytes
            cap = limit + FORM_OVERHEAD
            declared = request.headers.get("content-length", "")
            if declared.isdigit() and int(declared) > cap:
                raise _too_large(limit)
            receive, seen = request.receive, 0

            async def counted() -> Message:
                nonlocal seen
                message = await receive()
                seen += len(message.get("body", b""))
                if seen > cap:
                    raise _too_large(limit)
                return message

            return await handler(Request(request.scope, counted))

        return limited


router = APIRouter(prefix="/v1/workspaces", tags=["workspaces"], route_class=_UploadLimitRoute)


def _read(upload: BinaryIO, limit: int) -> bytes:
    chunks, size = [], 0
    while chunk := upload.read(CHUNK):
        size += len(chunk)
        if size > limit:
            raise _too_large(limit)
        chunks.append(chunk)
    return b"".join(chunks)


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    responses={413: {"description": "Upload too large"}, 422: {"description": "Bad mesh"}},
)
def create_workspace(
    owner: Owner,
    store: StoreDep,
    settings: SettingsDep,
    file: Annotated[UploadFile, File(description="A watertight STL, binary or ASCII, in cm.")],
    pitch: Annotated[
        float, Form(gt=0, allow_inf_nan=False, description="Voxel edge, cm.")
    ] = DEFAULT_PITCH,
) -> WorkspacePublic:
    """Voxelise the STL: the targets are the centres of the cubes inside the mesh."""
    data = _read(file.file, settings.max_upload_bytes)
    label = (file.filename or "upload")[:200]
    try:
        ws = Workspace.from_stl(data, pitch=pitch, max_voxels=settings.max_targets, label=label)
    except ValueError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, str(exc)) from exc
    return WorkspacePublic(**store.put_workspace(owner, ws))


@router.get("/{workspace_id}", responses={404: {"description": "Not found"}})
def read_workspace(workspace_id: str, owner: Owner, store: StoreDep) -> WorkspacePublic:
    summary = store.workspace_summary(owner, workspace_id)
    if summary is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "workspace not found")
    return WorkspacePublic(**summary)
