"""The workspace block of a problem file: where the targets come from (a built-in, a file, a
point list or a stored id), placed and voxelised."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from core.constraints import (
    Approach,
)
from core.problem import builtins as problems
from core.workspace import (
    DEFAULT_PITCH,
    GRID_MARGIN,
    MAX_CELLS,
    MAX_COORD,
    MAX_PITCH,
    MAX_POINTS,
    MAX_VOXELS,
    MIN_PITCH,
    Placement,
    Workspace,
    from_file,
    from_geometry,
    from_points,
    read_file,
)

from .limits import ID_PATTERN, Pitch, Point, WorkspaceResolver, wrap_errors
from .placement import ApproachSpec, PlacementSpec

SOURCES = ("builtin", "file", "stl", "points", "id")


class WorkspaceSpec(PlacementSpec):
    """Where the targets come from: exactly one of builtin, file (or stl), points or id,
    with a placement (units, scale, rotation, translation) for all but id."""

    builtin: str | None = Field(
        default=None,
        description="Name of a built-in problem whose workspace to use.",
        json_schema_extra={"enum": list(problems.NAMES)},
    )
    file: str | None = Field(
        default=None,
        min_length=1,
        description=(
            "Path to a mesh file (a watertight STL, OBJ, PLY, OFF, GLB or STEP; several "
            "bodies allowed) or a CSV point file (x,y,z per line, header optional; "
            "x,y,z,nx,ny,nz gives each target its approach direction, for approach.max_angle); the "
            "format is read from the content, else from the suffix. A relative path is "
            "resolved against the spec file's directory. Not accepted by the HTTP API: "
            "upload the file and use id."
        ),
    )
    stl: str | None = Field(
        default=None,
        min_length=1,
        description="The same as file (its older name).",
    )
    points: list[Point] | None = Field(
        default=None,
        min_length=1,
        max_length=MAX_POINTS,
        description=f"Explicit target points [[x, y, z], ...], in units (default cm); at "
        f"most {MAX_POINTS} points, each coordinate within +-{MAX_COORD:g}. A point may carry "
        "its approach direction, [x, y, z, nx, ny, nz] (all points or none; give "
        "approach.max_angle); the rotation turns it too.",
    )
    id: str | None = Field(
        default=None,
        pattern=ID_PATTERN,
        description="Id of a workspace uploaded to the service (resolved by the service "
        "only). Its file is placed with this block's units, scale, rotation and translation "
        "and voxelised at this pitch; a field left out takes the value the upload was made "
        "with.",
    )
    pitch: Pitch = Field(
        default=DEFAULT_PITCH,
        description=f"Voxel edge for mesh workspaces (and the seeding grid of point lists), "
        f"cm, in [{MIN_PITCH:g}, {MAX_PITCH:g}]. The grid (with a {GRID_MARGIN}-cell margin per "
        f"side) may have at most {MAX_CELLS:,} cells.",
    )
    approach: ApproachSpec | None = Field(
        default=None,
        description="How the tool must arrive at every target: within max_angle of a "
        "direction (docs/METHOD.md, Task constraints). Default: the built-in's, else none.",
    )

    @field_validator("builtin")
    @classmethod
    def _known_builtin(cls, v: str | None) -> str | None:
        if v is not None and v not in problems.NAMES:
            raise ValueError(
                f"unknown built-in workspace {v!r}; choose one of {', '.join(problems.NAMES)}"
            )
        return v

    @model_validator(mode="after")
    def _exactly_one(self) -> WorkspaceSpec:
        given = [k for k in SOURCES if getattr(self, k) is not None]
        if len(given) != 1:
            got = " and ".join(given) if given else "none"
            raise ValueError(f"give exactly one of builtin, file, points or id (got {got})")
        widths = {len(p) for p in self.points or ()}
        if len(widths) > 1:
            raise ValueError(
                "points: give every point as [x, y, z] or every point as [x, y, z, nx, ny, nz]"
            )
        ap = self.approach
        if widths == {6}:
            if ap is None:
                raise ValueError("points carry approach directions: give approach.max_angle")
            if ap.direction is not None:
                raise ValueError(
                    "points carry their own approach directions: leave approach.direction out"
                )
        elif ap is not None and ap.direction is None and not self._has_directions:
            raise ValueError(
                "approach.direction is needed: these targets carry no directions of their own"
            )
        return self

    @property
    def _has_directions(self) -> bool:
        # whether the targets may carry their own directions (a file or an upload: known
        # when it is read)
        if self.builtin is not None:
            return self.builtin in problems.ORIENTED
        if self.file is not None or self.stl is not None or self.id is not None:
            return True
        return self.points is not None and len(self.points[0]) == 6

    def to_approach(self, ws: Workspace, directions: np.ndarray | None = None) -> Approach | None:
        """The approach constraint of the built workspace ws (its targets in order), or None:
        a uniform direction (robot frame), or the points' own, a point file's or an upload's
        (directions, already in the robot frame) or the built-in's (with this max_angle),
        turned by the placement's rotation as the targets are."""
        ap = self.approach
        ref = problems.constraints(self.builtin) if self.builtin is not None else None
        rotation = self.placement().rotation

        def turned(directions: np.ndarray) -> np.ndarray:
            if rotation == Placement().rotation:
                return directions
            return np.asarray(directions, dtype=np.float64) @ np.asarray(rotation).T

        if ap is None:
            if ref is None or ref.approach is None:
                return None
            return Approach(turned(ref.approach.directions), ref.approach.max_angle)
        if ap.direction is not None:
            return Approach.uniform(ap.direction, ap.max_angle, ws.n_targets)
        if self.file is not None or self.stl is not None or self.id is not None:
            if directions is None:
                raise ValueError(
                    "approach.direction is needed: this file's targets carry no directions "
                    "(a CSV point file may give them as columns nx, ny, nz)"
                )
            return Approach(directions, ap.max_angle)
        if self.points is not None:
            return Approach(turned(np.array([p[3:] for p in self.points])), ap.max_angle)
        assert ref is not None and ref.approach is not None  # validated
        return Approach(turned(ref.approach.directions), ap.max_angle)

    @property
    def kind(self) -> str:
        """Which source is given: "builtin", "file", "stl", "points" or "id"."""
        for k in SOURCES:
            if getattr(self, k) is not None:
                return k
        raise AssertionError("unreachable: validated to hold exactly one source")

    def file_path(self, base_dir: str | Path | None = None) -> Path | None:
        """The path of file (or stl), a relative one anchored at base_dir; None without."""
        given = self.file or self.stl
        if given is None:
            return None
        path = Path(given).expanduser()
        return Path(base_dir) / path if not path.is_absolute() and base_dir else path

    def build(
        self,
        resolver: WorkspaceResolver | None = None,
        base_dir: str | Path | None = None,
        *,
        allow_paths: bool = True,
        max_targets: int | None = None,
    ) -> tuple[Workspace, np.ndarray | None]:
        """(the targets, placed in the robot frame; the (K, 3) directions a point file or an
        uploaded one gives them, robot frame, or None). base_dir anchors a relative file
        path; allow_paths=False refuses file paths (for specs from untrusted clients);
        max_targets caps the number of targets. Raises ValueError with a user-facing
        message."""
        directions = None
        cap_voxels = MAX_VOXELS if max_targets is None else max_targets
        cap_points = MAX_POINTS if max_targets is None else max_targets
        placement = self.placement()
        where = f"workspace.{self.kind}"
        if self.builtin is not None:
            name = self.builtin
            if self.pitch == DEFAULT_PITCH and placement.is_identity:
                ws = problems.workspace(name)
            elif name in problems.POINT_PROBLEMS:
                file = problems.POINT_PROBLEMS[name]
                points = json.loads((problems.DATA / file).read_text())
                ws = wrap_errors(
                    where,
                    lambda: from_points(
                        points, self.pitch, cap_points, placement=placement, label=name
                    ),
                )
            else:
                ws = wrap_errors(
                    where,
                    lambda: from_file(
                        problems.DATA / f"{name}.stl",
                        self.pitch,
                        placement,
                        cap_voxels,
                        cap_points,
                        label=name,
                        fmt="stl",
                    ),
                )
        elif self.file is not None or self.stl is not None:
            if not allow_paths:
                raise ValueError(
                    f"{where}: file paths are not accepted here; upload the file "
                    "(POST /v1/workspaces) and refer to it with workspace.id"
                )
            path = self.file_path(base_dir)
            assert path is not None
            geometry = wrap_errors(where, lambda: read_file(path, placement))
            ws = wrap_errors(
                where,
                lambda: from_geometry(geometry, self.pitch, cap_voxels, cap_points),
            )
            directions = geometry.directions
        elif self.points is not None:
            pts = [p[:3] for p in self.points]
            ws = wrap_errors(
                where, lambda: from_points(pts, self.pitch, cap_points, placement=placement)
            )
        else:
            if resolver is None:
                raise ValueError(
                    f"workspace id {self.id!r} needs the service: stored workspaces are only "
                    "available to jobs submitted over the HTTP API"
                )
            ws, directions = resolver(str(self.id), float(self.pitch), placement)
        if max_targets is not None and ws.n_targets > max_targets:
            raise ValueError(
                f"workspace has {ws.n_targets} targets, more than the limit of {max_targets}"
            )
        return ws, directions
