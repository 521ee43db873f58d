"""The workspace block of a problem file: where the targets come from (a built-in, a file, a
point list or a stored id), placed and voxelised."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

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
    MAX_SPACING,
    MAX_VOXELS,
    MIN_PITCH,
    MIN_SPACING,
    Geometry,
    Placement,
    Workspace,
    from_file,
    from_geometry,
    from_points,
    from_surface,
    mesh_names,
    read_file,
)

from .limits import (
    ID_PATTERN,
    Direction,
    FileResolver,
    MaxAngle,
    Pitch,
    Point,
    Position,
    Seed,
    SpecModel,
    WorkspaceResolver,
    _number,
    wrap_errors,
)
from .placement import ApproachSpec, PlacementSpec

SOURCES = ("builtin", "file", "stl", "points", "id")

Spacing = Annotated[float, _number(MIN_SPACING, MAX_SPACING)]


class FacesSpec(SpecModel):
    """Which faces of the part carry surface targets: those whose outward normal lies in a
    cone, and/or the part of the surface inside a box (both robot frame)."""

    normal: Direction | None = Field(
        default=None,
        description="Axis of the cone of outward normals to keep, robot frame (normalised); "
        "give max_angle with it. [0, 0, 1]: the faces that look up.",
    )
    max_angle: MaxAngle | None = Field(
        default=None,
        description="Half-angle of that cone, degrees, in (0, 180].",
    )
    box: tuple[Position, Position] | None = Field(
        default=None,
        description="[[x0, y0, z0], [x1, y1, z1]], cm, robot frame (after the placement): "
        "keep only the targets inside this box (min corner, then max corner).",
    )

    @model_validator(mode="after")
    def _complete(self) -> FacesSpec:
        if (self.normal is None) != (self.max_angle is None):
            raise ValueError("faces: give normal and max_angle together (the cone of normals)")
        if self.normal is None and self.box is None:
            raise ValueError("faces: give a normal cone (normal, max_angle) and/or a box")
        if self.box is not None and not all(
            a < b for a, b in zip(self.box[0], self.box[1], strict=True)
        ):
            raise ValueError("faces.box: the second corner must exceed the first in x, y and z")
        return self


class SurfaceSpec(SpecModel):
    """Targets on the part's surface instead of inside it: an even sampling of its faces,
    each target with its face's outward normal (docs/METHOD.md, Surface targets)."""

    spacing: Spacing = Field(
        description=f"Distance between neighbouring targets, cm, in [{MIN_SPACING:g}, "
        f"{MAX_SPACING:g}]: no two targets are closer, and the faces are filled up to it.",
    )
    faces: FacesSpec | None = Field(
        default=None, description="Only these faces (default: the whole surface)."
    )
    seed: Seed = Field(
        default=0,
        description="Seed of the sampling (the same spec gives the same targets; the run's "
        "seed does not change them).",
    )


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
            f"Path to a mesh file (a watertight {mesh_names()}; several "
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
    surface: SurfaceSpec | None = Field(
        default=None,
        description="Targets on the mesh's surface, each with its outward face normal "
        "(approach.from_normals), instead of voxel centres inside it. Only with a mesh file "
        "or an uploaded one (file or id); pitch is then only the seeding grid's.",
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
        if self.surface is not None and self.kind not in ("file", "stl", "id"):
            raise ValueError(
                f"surface samples a mesh file's faces: give workspace.file (or an uploaded "
                f"id) with it, not {self.kind}"
            )
        if ap is not None and ap.from_normals and self.surface is None:
            raise ValueError(
                "approach.from_normals takes each target's face normal: it needs surface "
                "targets (workspace.surface); else give approach.direction"
            )
        if self.surface is not None and ap is not None and ap.direction is None:
            if not ap.from_normals:
                raise ValueError(
                    "approach.direction or approach.from_normals is needed: surface targets "
                    "take their directions from the normals only when asked"
                )
            return self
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
        turned by the placement's rotation as the targets are. For surface targets,
        directions are their outward normals and from_normals turns them inward."""
        ap = self.approach
        if self.surface is not None:
            if ap is None:
                return None
            if ap.direction is not None:
                return Approach.uniform(ap.direction, ap.max_angle, ws.n_targets)
            assert ap.from_normals and directions is not None  # validated; build gives them
            return Approach(-np.asarray(directions), ap.max_angle)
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
        files: FileResolver | None = None,
    ) -> tuple[Workspace, np.ndarray | None]:
        """(the targets, placed in the robot frame; the (K, 3) directions a point file or an
        uploaded one gives them, robot frame, or None; for surface targets their outward
        unit normals). base_dir anchors a relative file path; allow_paths=False refuses
        file paths (for specs from untrusted clients); max_targets caps the number of
        targets; files(id) gives an upload's bytes and name (surface targets on an
        upload). Raises ValueError with a user-facing message."""
        directions = None
        cap_voxels = MAX_VOXELS if max_targets is None else max_targets
        cap_points = MAX_POINTS if max_targets is None else max_targets
        placement = self.placement()
        where = f"workspace.{self.kind}"
        if self.surface is not None:
            ws, directions = self._surface(base_dir, allow_paths, cap_points, files)
        elif self.builtin is not None:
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
            geometry = self._read_path(where, base_dir, allow_paths, placement)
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
                raise _needs_the_service(self.id)
            ws, directions = resolver(str(self.id), float(self.pitch), placement)
        if max_targets is not None and ws.n_targets > max_targets:
            raise ValueError(
                f"workspace has {ws.n_targets} targets, more than the limit of {max_targets}"
            )
        return ws, directions

    def _read_path(
        self, where: str, base_dir: str | Path | None, allow_paths: bool, placement: Placement
    ) -> Geometry:
        """The workspace's file, read from its path and placed (where paths are allowed)."""
        if not allow_paths:
            raise ValueError(
                f"{where}: file paths are not accepted here; upload the file "
                "(POST /v1/workspaces) and refer to it with workspace.id"
            )
        path = self.file_path(base_dir)
        assert path is not None
        return wrap_errors(where, lambda: read_file(path, placement))

    def _surface(
        self,
        base_dir: str | Path | None,
        allow_paths: bool,
        max_points: int,
        files: FileResolver | None,
    ) -> tuple[Workspace, np.ndarray]:
        """The surface targets of the file or upload and their outward normals."""
        surface = self.surface
        assert surface is not None
        placement = self.placement()
        where = f"workspace.{self.kind}"
        if self.id is not None:
            if files is None:
                raise _needs_the_service(self.id)
            data, name = files(str(self.id))
            geometry = wrap_errors(where, lambda: read_file(data, placement, name=name))
        else:
            geometry = self._read_path(where, base_dir, allow_paths, placement)
        arguments = surface_arguments(surface)
        return wrap_errors(
            "workspace",
            lambda: from_surface(
                geometry, pitch=float(self.pitch), max_points=max_points, **arguments
            ),
        )


def surface_arguments(surface: SurfaceSpec) -> dict[str, Any]:
    """The keyword arguments of core.workspace.from_surface a surface block gives (spacing,
    normal, max_angle, box, seed)."""
    faces = surface.faces
    return {
        "spacing": float(surface.spacing),
        "normal": None if faces is None or faces.normal is None else list(faces.normal),
        "max_angle": None if faces is None else faces.max_angle,
        "box": None if faces is None or faces.box is None else [list(c) for c in faces.box],
        "seed": int(surface.seed),
    }


def _needs_the_service(workspace_id: object) -> ValueError:
    return ValueError(
        f"workspace id {workspace_id!r} needs the service: stored workspaces are only "
        "available to jobs submitted over the HTTP API"
    )
