"""The robot block of a problem file: joints with fixed or free lengths, the base pose and the
masses."""

from __future__ import annotations

from typing import Any

from pydantic import (
    Field,
    GetJsonSchemaHandler,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic.json_schema import JsonSchemaValue
from pydantic_core import CoreSchema

from core.kinematics import base_frame
from core.problem import PARTS, Robot
from core.workspace import (
    MAX_COORD,
)

from .limits import (
    MAX_GRAVITY,
    MAX_JOINTS,
    MAX_LENGTH,
    MAX_MASS,
    MAX_R_MIN,
    MIN_R_MIN,
    Direction,
    Gravity,
    Length,
    Mass,
    Position,
    Radius,
    SpecModel,
    as_vec3,
)


class LengthSpec(SpecModel):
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


class JointSpec(SpecModel):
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


class RobotSpec(SpecModel):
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
            base_position=as_vec3(self.base_position),
            base_tangent=as_vec3(self.base_tangent),
            base_normal=as_vec3(self.base_normal),
            payload=float(self.payload),
            joint_masses=tuple(float(j.mass) for j in self.joints),
            gravity=as_vec3(self.gravity),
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
