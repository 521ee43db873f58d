"""Problem files: YAML or JSON specs of a design problem, as pydantic models reused by the API."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Literal, cast

import numpy as np
import pydantic
import trimesh
import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    GetJsonSchemaHandler,
    PrivateAttr,
    Tag,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

from core.constraints import (
    DEFAULT_CLEARANCE,
    MAX_OBSTACLES,
    Approach,
    Obstacle,
    Obstacles,
    TaskConstraints,
)
from core.kinematics import base_frame
from core.problem import DEFAULT_OBJECTIVE, PARTS, ObjectiveName, Problem, Robot, check_reachable
from core.problem import builtins as problems
from core.workspace import (
    DEFAULT_PITCH,
    MAX_ANGLE,
    MAX_COORD,
    MAX_PITCH,
    MAX_POINTS,
    MAX_SCALE,
    MAX_VOXELS,
    MIN_PITCH,
    MIN_SCALE,
    ROTATION_TOL,
    UNITS,
    Placement,
    Workspace,
    check_coords,
    euler_xyz,
    from_file,
    from_geometry,
    from_points,
    load_mesh,
    read_file,
)

MAX_JOINTS = 12
MAX_POPULATION = 10_000
MAX_GENERATIONS = 1_000
MAX_SEED = 2**63 - 1
DEFAULT_ALPHA = 95.0  # percent, when no built-in problem supplies one

# Physical ranges of every number a problem holds (cm, kg, m/s^2). They keep a spec far
# from overflow and from grids or kernels that no machine can hold: the product's limits,
# documented in the README's problem-file section and in each field's description.
MAX_LENGTH = 1_000.0  # cm: any base, spine or top (10 m)
MIN_R_MIN = 0.1  # cm
MAX_R_MIN = 10_000.0  # cm: a 10 m spine bends by less than 0.1 rad at this radius
MAX_MASS = 1_000.0  # kg: payload and each joint's mass
MAX_GRAVITY = 100.0  # m/s^2 per component (about 10 g)
MAX_DIRECTION = 1e6  # components of base_tangent and base_normal (normalised)
MIN_EPSILON, MAX_EPSILON = 1e-3, 100.0  # cm
MAX_SIGMA = 1e6  # objective units per percentage point
MIN_CLEARANCE, MAX_CLEARANCE = 0.05, 100.0  # cm
ID_PATTERN = r"^[0-9a-f]{32}$"
"""Job and workspace ids as the service makes them (uuid4 hex)."""

Objective = ObjectiveName
FileResolver = Callable[[str], tuple[bytes, str]]
"""files(id) -> (the file's bytes, its name): an uploaded file of the service, by id."""
WorkspaceResolver = Callable[[str, float, Placement], tuple[Workspace, np.ndarray | None]]
"""resolver(workspace_id, pitch, placement) -> (Workspace, directions): how the service turns
a stored id (an uploaded file) into targets, placed and voxelised as the workspace block
says, with the (K, 3) approach directions a point file gives them (robot frame) or None."""


def _number(lo: float | None = None, hi: float | None = None, *, gt: float | None = None) -> Any:
    # strict: "8" is not 8, and neither is True (lax mode reads YAML's "yes" as 1)
    return Field(strict=True, allow_inf_nan=False, ge=lo, le=hi, gt=gt)


Finite = Annotated[float, _number()]
Coord = Annotated[float, _number(-MAX_COORD, MAX_COORD)]
Length = Annotated[float, _number(0.0, MAX_LENGTH)]
Radius = Annotated[float, _number(MIN_R_MIN, MAX_R_MIN)]
Mass = Annotated[float, _number(0.0, MAX_MASS)]
Accel = Annotated[float, _number(-MAX_GRAVITY, MAX_GRAVITY)]
DirComponent = Annotated[float, _number(-MAX_DIRECTION, MAX_DIRECTION)]
Pitch = Annotated[float, _number(MIN_PITCH, MAX_PITCH)]
Epsilon = Annotated[float, _number(MIN_EPSILON, MAX_EPSILON)]
Sigma = Annotated[float, _number(0.0, MAX_SIGMA)]
Alpha = Annotated[float, _number(hi=100.0, gt=0.0)]
Percent = Annotated[float, _number(0.0, 100.0)]
Population = Annotated[int, Field(strict=True, ge=2, le=MAX_POPULATION)]
Generations = Annotated[int, Field(strict=True, ge=1, le=MAX_GENERATIONS)]
Seed = Annotated[int, Field(strict=True, ge=0, le=MAX_SEED)]
Position = tuple[Coord, Coord, Coord]
Gravity = tuple[Accel, Accel, Accel]
Units = Literal["mm", "cm", "m", "in"]
Scale = Annotated[float, _number(MIN_SCALE, MAX_SCALE)]
Angle = Annotated[float, _number(-MAX_ANGLE, MAX_ANGLE)]
Cosine = Annotated[float, _number(-1.0 - ROTATION_TOL, 1.0 + ROTATION_TOL)]
Row = tuple[Cosine, Cosine, Cosine]


def _rotation_kind(v: Any) -> str | None:
    # 3 numbers are Euler angles, 3 rows a matrix: the shape tells them apart
    if isinstance(v, list | tuple) and v:
        return "matrix" if isinstance(v[0], list | tuple) else "euler"
    return None


Rotation = Annotated[
    Annotated[tuple[Angle, Angle, Angle], Tag("euler")]
    | Annotated[tuple[Row, Row, Row], Tag("matrix")],
    Discriminator(
        _rotation_kind,
        custom_error_type="rotation_shape",
        custom_error_message="rotation must be 3 Euler angles [x, y, z] in degrees "
        "(intrinsic XYZ) or a 3x3 matrix [[r11, r12, r13], [r21, r22, r23], [r31, r32, r33]]",
    ),
]


def _direction(v: tuple[float, float, float]) -> tuple[float, float, float]:
    if not math.hypot(*v) >= 1e-6:
        raise ValueError("must be a non-zero vector (length >= 1e-6)")
    return v


Direction = Annotated[tuple[DirComponent, DirComponent, DirComponent], AfterValidator(_direction)]
MaxAngle = Annotated[float, _number(hi=180.0, gt=0.0)]
Clearance = Annotated[float, _number(MIN_CLEARANCE, MAX_CLEARANCE)]


def _point(v: tuple[float, ...]) -> tuple[float, ...]:
    # [x, y, z] is a target, [x, y, z, nx, ny, nz] a target with its approach direction
    if len(v) not in (3, 6):
        raise ValueError(
            "a point is [x, y, z] or, with its approach direction, [x, y, z, nx, ny, nz]"
        )
    if len(v) == 6 and not math.hypot(*v[3:]) >= 1e-6:
        raise ValueError("the direction (nx, ny, nz) must be a non-zero vector (length >= 1e-6)")
    return v


Point = Annotated[
    tuple[Coord, ...],
    AfterValidator(_point),
    Field(json_schema_extra={"minItems": 3, "maxItems": 6}),
]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ----------------------------------------------------------------------------- workspace


class ApproachSpec(_Spec):
    """The approach constraint: the tip tangent within max_angle of the direction."""

    direction: Direction | None = Field(
        default=None,
        description="Direction the tool travels into every target, robot frame (non-zero; "
        "normalised). Leave it out when the targets carry their own: points given as "
        "[x, y, z, nx, ny, nz], a CSV point file (a file or an upload) with columns nx, "
        "ny, nz, or a built-in with directions.",
    )
    max_angle: MaxAngle = Field(
        description="Largest angle between the tip tangent and the direction, degrees, in (0, 180]."
    )


class BoxSpec(_Spec):
    """An axis-aligned box, cm, robot frame."""

    min: Position = Field(description="Minimum corner, cm.")
    max: Position = Field(description="Maximum corner, cm (larger in every coordinate).")

    @model_validator(mode="after")
    def _ordered(self) -> BoxSpec:
        if not all(a < b for a, b in zip(self.min, self.max, strict=True)):
            raise ValueError("max must exceed min in every coordinate")
        return self

    def mesh(self) -> trimesh.Trimesh:
        lo, hi = np.array(self.min), np.array(self.max)
        mesh = trimesh.creation.box(extents=hi - lo)
        mesh.apply_translation((lo + hi) / 2)
        return mesh


class PlacementSpec(_Spec):
    """Where a file's geometry (or a point list) sits in the robot frame. Applied in this
    order: scale about the file's origin (units, then scale), rotate, translate
    (docs/METHOD.md, Workspaces and voxelisation). The same block in problem files, the
    HTTP API and the web form."""

    units: Units | None = Field(
        default=None,
        description=f"Unit of the file's numbers (or of the points): one of "
        f"{', '.join(UNITS)}; default cm. A STEP file states its own unit, which is applied "
        "(leave units out).",
    )
    scale: Scale = Field(
        default=1.0,
        description=f"Extra factor after the units, in [{MIN_SCALE:g}, {MAX_SCALE:g}].",
    )
    rotation: Rotation | None = Field(
        default=None,
        description="Rotation after scaling: 3 intrinsic XYZ Euler angles in degrees "
        f"(within +-{MAX_ANGLE:g}; about x, then the new y, then the new z), or a 3x3 "
        f"rotation matrix (orthonormal within {ROTATION_TOL:g}, determinant +1). Default none.",
    )
    translation: Position = Field(
        default=(0.0, 0.0, 0.0),
        description="Translation after the rotation, cm, robot frame, each within "
        f"+-{MAX_COORD:g}.",
    )

    @field_validator("rotation")
    @classmethod
    def _proper(cls, v: Any) -> Any:
        if v is not None and isinstance(v[0], tuple):
            Placement(rotation=v)  # orthonormal, determinant +1
        return v

    @property
    def placed(self) -> bool:
        """True when the placement moves or scales anything (a spec dumped with every
        default written out is not placed)."""
        return self.units not in (None, "cm") or not self.placement().is_identity

    def placement(self) -> Placement:
        """The core Placement of this block."""
        rotation = self.rotation
        if rotation is not None and not isinstance(rotation[0], tuple):
            rotation = euler_xyz(rotation)
        return Placement(
            units=self.units,
            scale=float(self.scale),
            rotation=cast(Any, rotation) if rotation is not None else Placement().rotation,
            translation=_vec(self.translation),
        )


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
        description="Path to a watertight mesh file (STL, OBJ, PLY, OFF, GLB or STEP; several "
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


SOURCES = ("builtin", "file", "stl", "points", "id")
PLACEMENT_FIELDS = ("units", "scale", "rotation", "translation")
"""The fields of a placement block, in the order they apply."""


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
        f"cm, in [{MIN_PITCH:g}, {MAX_PITCH:g}]. The grid (with a 3-cell margin per side) "
        "may have at most 20,000,000 cells.",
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

    def to_workspace(
        self,
        resolver: WorkspaceResolver | None = None,
        base_dir: str | Path | None = None,
        *,
        allow_paths: bool = True,
        max_targets: int | None = None,
    ) -> Workspace:
        """Build the targets, placed in the robot frame. base_dir anchors a relative file
        path; allow_paths=False refuses file paths (for specs from untrusted clients);
        max_targets caps the number of targets. Raises ValueError with a user-facing
        message."""
        return self.build(resolver, base_dir, allow_paths=allow_paths, max_targets=max_targets)[0]

    def build(
        self,
        resolver: WorkspaceResolver | None = None,
        base_dir: str | Path | None = None,
        *,
        allow_paths: bool = True,
        max_targets: int | None = None,
    ) -> tuple[Workspace, np.ndarray | None]:
        """(the workspace, as to_workspace builds it; the (K, 3) directions a point file or
        an uploaded one gives its targets, robot frame, or None)."""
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
                ws = _wrap(
                    where,
                    lambda: from_points(
                        points, self.pitch, cap_points, placement=placement, label=name
                    ),
                )
            else:
                ws = _wrap(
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
            geometry = _wrap_any(where, lambda: read_file(path, placement))
            ws = _wrap(
                where,
                lambda: from_geometry(geometry, self.pitch, cap_voxels, cap_points),
            )
            directions = geometry.directions
        elif self.points is not None:
            pts = [p[:3] for p in self.points]
            ws = _wrap(where, lambda: from_points(pts, self.pitch, cap_points, placement=placement))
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


def _wrap(where: str, build: Callable[[], Workspace]) -> Workspace:
    try:
        return build()
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


# ----------------------------------------------------------------------------- robot


class LengthSpec(_Spec):
    """A length, cm: fixed (value) or a free design variable (bounds). Input shorthand: a bare
    number is a fixed value, a 2-list [lo, hi] free bounds."""

    value: Length | None = Field(
        default=None, description=f"Fixed length, cm, in [0, {MAX_LENGTH:g}]."
    )
    bounds: tuple[Length, Length] | None = Field(
        default=None,
        description=f"Free length: [lower, upper] bounds, cm "
        f"(0 <= lower <= upper <= {MAX_LENGTH:g}).",
    )

    @model_validator(mode="before")
    @classmethod
    def _shorthand(cls, data: Any) -> Any:
        if isinstance(data, int | float) and not isinstance(data, bool):
            return {"value": data}
        if isinstance(data, list | tuple):
            return {"bounds": data}
        if isinstance(data, dict | LengthSpec):
            return data
        raise ValueError(
            "a length must be a number (fixed), a list [lo, hi] (free), "
            "{value: x} or {bounds: [lo, hi]}"
        )

    @field_validator("bounds")
    @classmethod
    def _ordered(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and v[0] > v[1]:
            raise ValueError(f"lower bound {v[0]:g} > upper bound {v[1]:g}")
        return v

    @model_validator(mode="after")
    def _one_of(self) -> LengthSpec:
        if (self.value is None) == (self.bounds is None):
            raise ValueError("give exactly one of value (fixed) or bounds (free)")
        return self

    @property
    def free(self) -> bool:
        return self.bounds is not None

    @classmethod
    def __get_pydantic_json_schema__(
        cls, core_schema: CoreSchema, handler: GetJsonSchemaHandler
    ) -> JsonSchemaValue:
        # Document the shorthand inputs next to the object form.
        obj = handler(core_schema)
        number = {"type": "number", "minimum": 0, "maximum": MAX_LENGTH}
        return {
            "title": obj.pop("title", cls.__name__),
            "description": obj.pop("description", ""),
            "anyOf": [
                {**number, "description": "fixed length, cm"},
                {
                    "type": "array",
                    "items": number,
                    "minItems": 2,
                    "maxItems": 2,
                    "description": "free length: [lower, upper], cm",
                },
                obj,
            ],
        }


def _fixed(v: float = 0.0) -> LengthSpec:
    return LengthSpec(value=v)


class JointSpec(_Spec):
    """One joint: rigid base, constant-curvature spine, rigid top."""

    base: LengthSpec = Field(default=_fixed(), description="Rigid base length, cm.")
    spine: LengthSpec = Field(default=_fixed(), description="Bending spine length, cm.")
    top: LengthSpec = Field(default=_fixed(), description="Rigid top length, cm.")
    r_min: Radius = Field(
        description=f"Minimum bend radius of the spine, cm, in [{MIN_R_MIN:g}, {MAX_R_MIN:g}]."
    )
    mass: Mass = Field(
        default=1.0,
        description=f"Joint mass at its centre line's centroid, kg, in [0, {MAX_MASS:g}].",
    )


class RobotSpec(_Spec):
    """An m-joint robot; its free lengths, joint by joint (base, spine, top), form the design."""

    joints: list[JointSpec] = Field(
        min_length=1, max_length=MAX_JOINTS, description="Joints from base to tip."
    )
    base_position: Position = Field(
        default=(0.0, 0.0, 0.0),
        description=f"Base position r_b, cm, each coordinate within +-{MAX_COORD:g}.",
    )
    base_tangent: Direction = Field(
        default=(0.0, 0.0, 1.0),
        validate_default=True,
        description="Base tangent t_b (non-zero; normalised).",
    )
    base_normal: Direction = Field(
        default=(1.0, 0.0, 0.0),
        validate_default=True,
        description="Base normal n_b (non-zero, not parallel to t_b; orthogonalised).",
    )
    payload: Mass = Field(
        default=1.0, description=f"Payload mass at the tip, kg, in [0, {MAX_MASS:g}]."
    )
    gravity: Gravity = Field(
        default=(0.0, 0.0, -9.81),
        description=f"Gravity vector, m/s^2, each component within +-{MAX_GRAVITY:g}.",
    )

    @field_validator("base_normal")
    @classmethod
    def _not_parallel(
        cls, v: tuple[float, float, float], info: ValidationInfo
    ) -> tuple[float, float, float]:
        tangent = info.data.get("base_tangent")
        if tangent is not None:
            try:
                base_frame((0.0, 0.0, 0.0), tangent, v)  # the checks Robot will apply
            except ValueError as exc:
                raise ValueError(str(exc)) from exc
        return v

    @model_validator(mode="after")
    def _some_free(self) -> RobotSpec:
        if self.n_free == 0:
            raise ValueError(
                "the robot needs at least one free length: give some base, spine or top "
                "as bounds [lo, hi]"
            )
        return self

    @property
    def n_free(self) -> int:
        return sum(p.free for j in self.joints for p in (j.base, j.spine, j.top))

    @property
    def names(self) -> list[str]:
        """Free length names in design-vector order: l_b1, l_s1, ..., l_t3."""
        return [
            f"l_{PARTS[p]}{j + 1}"
            for j, joint in enumerate(self.joints)
            for p, part in enumerate((joint.base, joint.spine, joint.top))
            if part.free
        ]

    def to_robot(self) -> Robot:
        """The Robot; free lengths ordered joint by joint, base, spine, top (the paper's
        (l_b1, l_s1, l_b2, l_s2, l_b3, l_s3, l_t3) for the built-ins)."""
        lengths: list[tuple[float, float, float]] = []
        free: list[tuple[int, int]] = []
        lower: list[float] = []
        upper: list[float] = []
        for j, joint in enumerate(self.joints):
            row = [0.0, 0.0, 0.0]  # free entries are overwritten by the design vector
            for p, part in enumerate((joint.base, joint.spine, joint.top)):
                if part.bounds is not None:
                    free.append((j, p))
                    lower.append(float(part.bounds[0]))
                    upper.append(float(part.bounds[1]))
                else:
                    row[p] = float(part.value or 0.0)
            lengths.append((row[0], row[1], row[2]))
        return Robot(
            lengths=tuple(lengths),
            free=tuple(free),
            lower=tuple(lower),
            upper=tuple(upper),
            r_min=tuple(float(j.r_min) for j in self.joints),
            base_position=_vec(self.base_position),
            base_tangent=_vec(self.base_tangent),
            base_normal=_vec(self.base_normal),
            payload=float(self.payload),
            joint_masses=tuple(float(j.mass) for j in self.joints),
            gravity=_vec(self.gravity),
        )

    @classmethod
    def from_robot(cls, robot: Robot) -> RobotSpec:
        """The spec of a Robot whose free lengths are in spec order (joint, then part)."""
        if list(robot.free) != sorted(robot.free):
            raise ValueError(
                "a robot spec orders free lengths joint by joint (base, spine, top); "
                f"this robot's order is {robot.names}"
            )
        index = {jp: k for k, jp in enumerate(robot.free)}
        masses = robot.masses
        joints = []
        for j in range(robot.m):
            parts = []
            for p in range(3):
                k = index.get((j, p))
                if k is None:
                    parts.append(LengthSpec(value=float(robot.lengths[j][p])))
                else:
                    parts.append(LengthSpec(bounds=(robot.lower[k], robot.upper[k])))
            joints.append(
                JointSpec(
                    base=parts[0],
                    spine=parts[1],
                    top=parts[2],
                    r_min=robot.r_min[j],
                    mass=float(masses[j]),
                )
            )
        return cls(
            joints=joints,
            base_position=robot.base_position,
            base_tangent=robot.base_tangent,
            base_normal=robot.base_normal,
            payload=robot.payload,
            gravity=robot.gravity,
        )


def _vec(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


# ----------------------------------------------------------------------------- problem


class ProblemSpec(_Spec):
    """Everything a Problem holds. Fields left out (None) take the built-in problem's value
    when workspace.builtin is given, else the documented default."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={
            "examples": [
                {
                    "name": "two_joint_demo",
                    "workspace": {"points": [[10, 0, 30], [0, 10, 35]]},
                    "robot": {
                        "joints": [
                            {"base": [4, 30], "spine": [2, 30], "r_min": 10},
                            {"spine": [2, 25], "top": [10, 40], "r_min": 8},
                        ]
                    },
                    "objective": "total_length",
                    "alpha": 100,
                }
            ]
        },
    )

    name: str = Field(default="custom", min_length=1, max_length=200, description="Label.")
    workspace: WorkspaceSpec = Field(description="The targets to reach.")
    robot: RobotSpec | None = Field(
        default=None,
        validate_default=True,
        description="The robot; may be left out only with workspace.builtin (then the "
        "built-in problem's robot is used).",
    )
    objective: Objective | None = Field(
        default=None,
        description=f"Objective; default the built-in's, else {DEFAULT_OBJECTIVE!r}.",
    )
    alpha: Alpha | None = Field(
        default=None,
        description=f"Required reachability, percent in (0, 100]; default the built-in's, "
        f"else {DEFAULT_ALPHA:g}.",
    )
    sigma: Sigma = Field(
        default=0.33,
        description=f"Penalty per percentage point of reachability below alpha, in "
        f"[0, {MAX_SIGMA:g}].",
    )
    epsilon: Epsilon = Field(
        default=1.0,
        description=f"IK tolerance to a target, cm, in [{MIN_EPSILON:g}, {MAX_EPSILON:g}].",
    )
    ik_band_low: Percent = Field(
        default=90.0,
        description="Run IK when the FK estimate lies in [ik_band_low, alpha), percent.",
    )
    seed: Seed = Field(default=0, description="Common-random-number seed.")
    population: Population | None = Field(
        default=None,
        description="Suggested population size of a run (a run may set its own); default "
        "the built-in's, else the optimiser's default.",
    )
    generations: Generations | None = Field(
        default=None,
        description="Suggested number of generations of a run (a run may set its own); "
        "default the built-in's, else the optimiser's default.",
    )
    obstacles: list[ObstacleSpec] | None = Field(
        default=None,
        max_length=MAX_OBSTACLES,
        description=f"Obstacles the robot's centre line must keep clearance from (at most "
        f"{MAX_OBSTACLES}); default the built-in's, else none; [] for none.",
    )
    clearance: Clearance | None = Field(
        default=None,
        description=f"How far every centre-line point must stay from the obstacles, cm (body "
        f"radius plus margin), in [{MIN_CLEARANCE:g}, {MAX_CLEARANCE:g}]; default the "
        f"built-in's, else {DEFAULT_CLEARANCE:g}.",
    )
    default_design: list[Finite] | None = Field(
        default=None,
        max_length=3 * MAX_JOINTS,
        description="A design (free lengths, cm) to evaluate when none is given; default "
        "the built-in's, else the middle of the bounds.",
    )

    _base_dir: Path | None = PrivateAttr(default=None)

    @field_validator("robot")
    @classmethod
    def _robot_or_builtin(cls, v: RobotSpec | None, info: ValidationInfo) -> RobotSpec | None:
        ws = info.data.get("workspace")
        if v is None and ws is not None and ws.builtin is None:
            raise ValueError(
                "a robot is required unless workspace.builtin names a built-in problem"
            )
        return v

    @field_validator("default_design")
    @classmethod
    def _design_fits(cls, v: list[float] | None, info: ValidationInfo) -> list[float] | None:
        robot = info.data.get("robot")
        if v is not None and robot is not None:
            _check_design(v, robot.to_robot())
        return v

    @classmethod
    def builtin(cls, name: str, seed: int = 0) -> ProblemSpec:
        """The spec equivalent to core.problem.builtins.builtin(name, seed)."""
        p = problems.builtin(name, seed=seed)
        tc = p.constraints
        ap, obs = (None, None) if tc is None else (tc.approach, tc.obstacles)
        return cls(
            name=p.name,
            workspace=WorkspaceSpec(
                builtin=name,
                pitch=p.workspace.pitch,
                approach=None if ap is None else ApproachSpec(max_angle=ap.max_angle),
            ),
            obstacles=None if obs is None else [ObstacleSpec(builtin=o.label) for o in obs.items],
            clearance=None if obs is None else obs.clearance,
            robot=RobotSpec.from_robot(p.robot),
            objective=cast(Objective, p.objective),
            alpha=p.alpha,
            sigma=p.sigma,
            epsilon=p.epsilon,
            ik_band_low=p.ik_band_low,
            seed=p.seed,
            generations=problems.GENERATIONS[name],
            default_design=None if p.default_design is None else list(p.default_design),
        )

    @property
    def base_dir(self) -> Path | None:
        """The directory of the problem file this spec was read from (None: not a file)."""
        return self._base_dir

    @property
    def objective_name(self) -> str:
        """The objective this spec gives, else its built-in's, else the default."""
        if self.objective is not None:
            return self.objective
        if self.workspace.builtin is not None:
            return problems.builtin(self.workspace.builtin).objective
        return DEFAULT_OBJECTIVE

    @property
    def suggested_generations(self) -> int | None:
        """The generations this spec suggests for a run, else its built-in's (None: none)."""
        if self.generations is not None:
            return int(self.generations)
        if self.workspace.builtin is not None:
            return problems.GENERATIONS[self.workspace.builtin]
        return None

    def to_problem(
        self,
        resolver: WorkspaceResolver | None = None,
        base_dir: str | Path | None = None,
        *,
        allow_paths: bool = True,
        max_targets: int | None = None,
        check_reach: bool = True,
        files: FileResolver | None = None,
    ) -> Problem:
        """Build the Problem. resolver(id, pitch, placement) turns a stored workspace id into a
        Workspace, files(id) an uploaded file into its bytes and name (for obstacles); base_dir
        anchors a relative file path (default: the spec file's directory when the
        spec came from load_spec). See WorkspaceSpec.to_workspace for the other options.
        check_reach=False builds a problem whose targets are all beyond the robot's reach
        (for a preview). Raises ValueError with a user-facing message."""
        ref = None
        if self.workspace.builtin is not None:
            ref = problems.builtin(self.workspace.builtin, seed=self.seed)
        robot = self.robot.to_robot() if self.robot is not None else None
        if robot is None:
            assert ref is not None  # enforced by validation
            robot = ref.robot
        workspace, directions = self.workspace.build(
            resolver,
            self._base_dir if base_dir is None else base_dir,
            allow_paths=allow_paths,
            max_targets=max_targets,
        )
        design: tuple[float, ...] | None = None
        if self.default_design is not None:
            design = tuple(_check_design(self.default_design, robot))
        elif ref is not None and self.robot is None:
            design = ref.default_design
        constraints = TaskConstraints(
            _wrap_any(
                "workspace.approach", lambda: self.workspace.to_approach(workspace, directions)
            ),
            self._obstacles(
                ref, self._base_dir if base_dir is None else base_dir, allow_paths, files
            ),
        )
        if constraints.obstacles is not None:
            obstacles = constraints.obstacles
            _wrap_any("obstacles", lambda: obstacles.check_base(robot.base_position))
        problem = Problem(
            name=self.name,
            robot=robot,
            workspace=workspace,
            objective=self.objective_name,
            alpha=_pick(self.alpha, ref.alpha if ref else None, DEFAULT_ALPHA),
            sigma=float(self.sigma),
            seed=int(self.seed),
            epsilon=float(self.epsilon),
            ik_band_low=float(self.ik_band_low),
            default_design=design,
            constraints=constraints,
        )
        if check_reach:
            check_reachable(problem)  # a run that can reach nothing is refused with the reason
        return problem

    def _obstacles(
        self,
        ref: Problem | None,
        base_dir: str | Path | None,
        allow_paths: bool,
        files: FileResolver | None = None,
    ) -> Obstacles | None:
        """The problem's obstacles: these specs, else the built-in's (with this clearance)."""
        held = ref.constraints.obstacles if ref is not None and ref.constraints else None
        if self.obstacles is None and held is None:
            if self.clearance is not None:
                raise ValueError("clearance: it needs obstacles (give obstacles)")
            return None
        clearance = float(_pick(self.clearance, held.clearance if held else None,
                                DEFAULT_CLEARANCE))  # fmt: skip
        if self.obstacles is None:
            assert held is not None
            return held if clearance == held.clearance else Obstacles.build(held.items, clearance)
        if not self.obstacles:
            return None
        items: list[Obstacle] = []
        for i, o in enumerate(self.obstacles):
            try:
                items.append(o.to_obstacle(base_dir, allow_paths=allow_paths, files=files))
            except ValueError as exc:
                raise ValueError(f"obstacles.{i}: {exc}") from exc
        return _wrap_any("obstacles", lambda: Obstacles.build(items, clearance))


def _wrap_any(where: str, build: Callable[[], Any]) -> Any:
    try:
        return build()
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def _pick(*values: Any) -> Any:
    """The first value that is not None."""
    return next(v for v in values if v is not None)


def _check_design(design: list[float], robot: Robot) -> list[float]:
    if len(design) != len(robot.free):
        raise ValueError(
            f"default_design has {len(design)} lengths; the robot has {len(robot.free)} free "
            f"lengths ({', '.join(robot.names)})"
        )
    lo, hi = robot.bounds
    for name, x, a, b in zip(robot.names, design, lo, hi, strict=True):
        if not (math.isfinite(x) and a <= x <= b):
            raise ValueError(f"default_design: {name} = {x:g} lies outside [{a:g}, {b:g}]")
    return [float(x) for x in design]


# ----------------------------------------------------------------------------- files


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's floats: plain 1e3 and 2E-1 are numbers, as in
    JSON, not strings (YAML 1.1 needs a dot). Quoted "8" stays a string and is refused."""


_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def load_spec(path: str | Path) -> ProblemSpec:
    """Read a problem file: JSON for .json, YAML otherwise. Unreadable or unparsable files
    raise ValueError; an invalid spec raises pydantic.ValidationError (also a ValueError).
    A relative workspace.stl is resolved against the file's directory by to_problem()."""
    path = Path(path)
    spec = ProblemSpec.model_validate(read_problem_file(path))
    spec._base_dir = path.resolve().parent
    return spec


def read_problem_file(path: Path) -> dict[str, Any]:
    """The fields a problem file holds, not yet validated; ValueError for a file that cannot
    be read or parsed, or that holds no mapping."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise ValueError(f"problem file not found: {path}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read problem file {path}: {exc}") from exc
    data: Any
    if path.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(
                f"{path}: invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}"
            ) from exc
    else:
        try:
            data = yaml.load(text, Loader=_YamlLoader)
        except yaml.YAMLError as exc:
            raise ValueError(f"{path}: invalid YAML: {exc}") from exc
    if data is None:
        raise ValueError(f"{path}: the problem file is empty")
    if not isinstance(data, dict):
        raise ValueError(
            f"{path}: a problem file must hold a mapping of fields (name, workspace, robot, "
            f"...), got {type(data).__name__}"
        )
    return data


def problem_from_arg(arg: str) -> Problem:
    """A Problem from a built-in name or the path of a YAML/JSON problem file; every failure
    raises ValueError with a user-facing message (validation errors one per line)."""
    if arg in problems.NAMES:
        return problems.builtin(arg)
    return spec_from_arg(arg).to_problem()


def spec_from_arg(arg: str) -> ProblemSpec:
    """The spec of a built-in name or of a YAML/JSON problem file; failures raise ValueError
    as problem_from_arg's do."""
    if arg in problems.NAMES:
        return ProblemSpec.builtin(arg)
    path = Path(arg).expanduser()
    if not path.is_file():
        raise ValueError(
            f"unknown problem {arg!r}: not a built-in problem "
            f"({', '.join(problems.NAMES)}) nor an existing problem file"
        )
    try:
        return load_spec(path)
    except pydantic.ValidationError as exc:
        raise ValueError(f"invalid problem file {path}:\n{format_validation_error(exc)}") from exc


def format_validation_error(
    exc: pydantic.ValidationError, names: dict[str, str] | None = None
) -> str:
    """One "field.path: message" line per error, e.g.
    "robot.joints.0.r_min: Input should be greater than 0". names : what to call a
    top-level field instead (a command-line option, say)."""
    lines = []
    for err in exc.errors():
        parts = [str(part) for part in err["loc"]]
        if parts and names and parts[0] in names:
            parts[0] = names[parts[0]]
        loc = ".".join(parts) or "(spec)"
        msg = err["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, ") :]
        lines.append(f"{loc}: {msg}")
    return "\n".join(lines)


__all__ = [
    "ApproachSpec",
    "BoxSpec",
    "JointSpec",
    "LengthSpec",
    "ObstacleSpec",
    "PlacementSpec",
    "ProblemSpec",
    "RobotSpec",
    "WorkspaceResolver",
    "WorkspaceSpec",
    "format_validation_error",
    "load_spec",
    "problem_from_arg",
    "spec_from_arg",
]
