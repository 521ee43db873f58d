"""The product's limits on every number a problem file holds, and the annotated field types that
enforce them (cm, kg, m/s^2; docs/METHOD.md)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
)

from core.optim import MIN_POPULATION
from core.problem import ObjectiveName
from core.workspace import (
    MAX_COORD,
    MAX_EULER_ANGLE,
    MAX_PITCH,
    MAX_SCALE,
    MIN_PITCH,
    MIN_SCALE,
    ROTATION_TOL,
    Placement,
    Workspace,
)

MAX_JOINTS = 12
MAX_POPULATION = 10_000
MAX_GENERATIONS = 1_000
MAX_SEED = 2**63 - 1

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
Population = Annotated[int, Field(strict=True, ge=MIN_POPULATION, le=MAX_POPULATION)]
Generations = Annotated[int, Field(strict=True, ge=1, le=MAX_GENERATIONS)]
Seed = Annotated[int, Field(strict=True, ge=0, le=MAX_SEED)]
Position = tuple[Coord, Coord, Coord]
Gravity = tuple[Accel, Accel, Accel]
Scale = Annotated[float, _number(MIN_SCALE, MAX_SCALE)]
Angle = Annotated[float, _number(-MAX_EULER_ANGLE, MAX_EULER_ANGLE)]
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


class SpecModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


T = TypeVar("T")


def wrap_errors(where: str, build: Callable[[], T]) -> T:
    """build(), its ValueError prefixed with where in the spec the input was."""
    try:
        return build()
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from exc


def as_vec3(v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
