"""Where a file's geometry sits in the robot frame: the placement block of a workspace or
obstacle, its crop box and its approach directions."""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import trimesh
from pydantic import (
    Field,
    field_validator,
    model_validator,
)

from core.workspace import (
    MAX_COORD,
    MAX_EULER_ANGLE,
    MAX_SCALE,
    MIN_SCALE,
    ROTATION_TOL,
    UNITS,
    Placement,
    Units,
    euler_xyz,
)

from .limits import Direction, MaxAngle, Position, Rotation, Scale, SpecModel, as_vec3

PLACEMENT_FIELDS = ("units", "scale", "rotation", "translation")
"""The fields of a placement block, in the order they apply."""


class ApproachSpec(SpecModel):
    """The approach constraint: the tip tangent within max_angle of the direction (given,
    the targets' own, or from the surface normals)."""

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
    from_normals: bool = Field(
        default=False,
        description="Each target's direction is its face normal turned inward: the tool "
        "arrives at a surface target (workspace.surface) head-on, travelling against the "
        "outward normal, into the part. Leave direction out.",
    )

    @model_validator(mode="after")
    def _one_direction(self) -> ApproachSpec:
        if self.from_normals and self.direction is not None:
            raise ValueError("give approach.direction or approach.from_normals, not both")
        return self


class BoxSpec(SpecModel):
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


class PlacementSpec(SpecModel):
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
        f"(within +-{MAX_EULER_ANGLE:g}; about x, then the new y, then the new z), or a 3x3 "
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
            translation=as_vec3(self.translation),
        )
