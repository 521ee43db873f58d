"""An obstacle of a problem file: a shipped mesh by name or a mesh file, placed like a
workspace."""

from __future__ import annotations

from pathlib import Path

import trimesh
from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from core.constraints import (
    Obstacle,
)
from core.problem import builtins as problems
from core.workspace import (
    check_coords,
    load_mesh,
    mesh_names,
)

from .limits import ID_PATTERN, FileResolver
from .placement import BoxSpec, PlacementSpec


class ObstacleSpec(PlacementSpec):
    """One obstacle: exactly one of builtin, file, id or box, placed by units, scale,
    rotation and translation as a workspace's file is. The robot's centre line must stay the
    problem's clearance away from it (docs/METHOD.md, Task constraints)."""

    builtin: str | None = Field(
        default=None,
        description="Name of an obstacle mesh shipped with crdesign (cm).",
        json_schema_extra={"enum": list(problems.OBSTACLES)},
    )
    file: str | None = Field(
        default=None,
        min_length=1,
        description=f"Path to a watertight mesh file ({mesh_names()}; several "
        "bodies allowed); a relative path is resolved against the spec file's directory. "
        "Not accepted by the HTTP API: upload the file and use id.",
    )
    id: str | None = Field(
        default=None,
        pattern=ID_PATTERN,
        description="Id of a file uploaded to the service (POST /v1/workspaces), placed by "
        "this block only (the upload's own placement is not used).",
    )
    box: BoxSpec | None = Field(
        default=None, description="An axis-aligned box (before the placement), cm."
    )
    label: str | None = Field(
        default=None, max_length=200, description="A name for messages and views."
    )

    @field_validator("builtin")
    @classmethod
    def _known_obstacle(cls, v: str | None) -> str | None:
        if v is not None and v not in problems.OBSTACLES:
            raise ValueError(
                f"unknown built-in obstacle {v!r}; choose one of {', '.join(problems.OBSTACLES)}"
            )
        return v

    @model_validator(mode="after")
    def _exactly_one(self) -> ObstacleSpec:
        given = [k for k in ("builtin", "file", "id", "box") if getattr(self, k) is not None]
        if len(given) != 1:
            got = " and ".join(given) if given else "none"
            raise ValueError(f"give exactly one of builtin, file, id or box (got {got})")
        return self

    def to_obstacle(
        self,
        base_dir: str | Path | None = None,
        *,
        allow_paths: bool = True,
        files: FileResolver | None = None,
    ) -> Obstacle:
        """The Obstacle, placed (ValueError with a user-facing message). files(id) gives an
        uploaded file's bytes and name (the service's)."""
        placement = self.placement()
        if self.builtin is not None or self.box is not None:
            if self.builtin is not None:
                mesh, label = problems.obstacle_mesh(self.builtin), self.builtin
            else:
                assert self.box is not None
                mesh, label = self.box.mesh(), "box"
            if not placement.is_identity:
                vertices = placement.apply(mesh.vertices)
                check_coords(vertices, "obstacle vertex")
                mesh = trimesh.Trimesh(vertices=vertices, faces=mesh.faces, process=False)
            return Obstacle(mesh, self.label or label)
        if self.id is not None:
            if files is None:
                raise ValueError(
                    f"id: obstacle id {self.id!r} needs the service: uploaded files are only "
                    "available to jobs submitted over the HTTP API"
                )
            data, name = files(self.id)
            return Obstacle(load_mesh(data, placement, name=name), self.label or name)
        assert self.file is not None
        if not allow_paths:
            raise ValueError(
                "file: file paths are not accepted here; upload the file (POST "
                "/v1/workspaces) and refer to it with id, or use builtin or box"
            )
        path = Path(self.file).expanduser()
        if not path.is_absolute() and base_dir is not None:
            path = Path(base_dir) / path
        return Obstacle(load_mesh(path, placement), self.label or path.name)
