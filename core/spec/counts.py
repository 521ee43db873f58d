"""A joint count as a design variable: a problem whose ``robot.joints`` gives a range of
counts instead of a list, expanded into one ordinary problem per count.

    robot:
      joints:
        count: [2, 5]                                      # every count from 2 to 5
        joint: {base: [4, 30], spine: [2, 30], r_min: 8.3}  # each joint
        last: {top: [36, 60]}                               # what the last joint adds

Joint i of an n-joint robot is ``joint``; the last is ``joint`` with ``last``'s fields laid
over it. Each expanded problem is validated as any problem file is, so its messages name
the same fields.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pydantic
from pydantic import BaseModel, ConfigDict, Field, StrictInt, model_validator

from core.problem.builtins import DATA
from core.spec.limits import MAX_JOINTS
from core.spec.load import format_validation_error, read_problem_file
from core.spec.problem import ProblemSpec

# built-in problems whose joint count is a range: their problem files
BUILTINS = {"mobile_platform_joints": DATA / "mobile_platform_joints.yaml"}


class JointRangeSpec(BaseModel):
    """The joints of a robot whose count is a design variable."""

    model_config = ConfigDict(extra="forbid")

    count: tuple[StrictInt, StrictInt] = Field(
        description="The fewest and the most joints, inclusive."
    )
    joint: dict[str, Any] = Field(description="Every joint, as one entry of a joints list.")
    last: dict[str, Any] = Field(
        default_factory=dict, description="Fields that replace the last joint's (its top)."
    )

    @model_validator(mode="after")
    def _counts(self) -> JointRangeSpec:
        lo, hi = self.count
        if not 1 <= lo <= hi <= MAX_JOINTS:
            raise ValueError(
                f"count: [{lo}, {hi}] must satisfy 1 <= fewest <= most <= {MAX_JOINTS}"
            )
        return self

    def joints(self, n: int) -> list[dict[str, Any]]:
        """The joints list of the n-joint robot."""
        out = [copy.deepcopy(self.joint) for _ in range(n)]
        out[-1].update(copy.deepcopy(self.last))
        return out


def joint_range(data: Any) -> JointRangeSpec | None:
    """The joint range of a problem's raw data (a dict as a problem file holds it), or None
    for a problem with a joints list. ValueError for a malformed range."""
    if not isinstance(data, dict):
        return None
    robot = data.get("robot")
    joints = robot.get("joints") if isinstance(robot, dict) else None
    if not isinstance(joints, dict):
        return None
    try:
        return JointRangeSpec.model_validate(joints)
    except pydantic.ValidationError as exc:
        lines = format_validation_error(exc).splitlines()
        raise ValueError("\n".join(f"robot.joints.{line}" for line in lines)) from exc


def expand(data: dict[str, Any]) -> dict[int, ProblemSpec]:
    """One validated ProblemSpec per joint count of a problem whose robot.joints is a range,
    named NAME-Nj. pydantic.ValidationError (a ValueError) for a count's invalid problem,
    prefixed with the count."""
    spec_range = joint_range(data)
    if spec_range is None:
        raise ValueError(
            "robot.joints: a joint range {count: [fewest, most], joint: ...} is needed"
        )
    lo, hi = spec_range.count
    out = {}
    for n in range(lo, hi + 1):
        one = copy.deepcopy(data)
        one["robot"]["joints"] = spec_range.joints(n)
        one.pop("default_design", None)  # its length depends on the count
        name = one.get("name", "custom")
        one["name"] = f"{name}-{n}j"
        try:
            out[n] = ProblemSpec.model_validate(one)
        except pydantic.ValidationError as exc:
            raise ValueError(f"with {n} joints:\n{format_validation_error(exc)}") from exc
    return out


def count_specs(arg: str) -> dict[int, ProblemSpec] | None:
    """The per-count problems of a built-in name or problem file whose joint count is a
    range, or None when arg is an ordinary problem (or no problem file at all: the caller's
    own loader says why). ValueError with a user-facing message for a bad range."""
    path = BUILTINS.get(arg) or Path(arg).expanduser()
    if not path.is_file():
        return None
    data = read_problem_file(path)
    if joint_range(data) is None:
        return None
    specs = expand(data)
    for spec in specs.values():
        spec._base_dir = path.resolve().parent
    return specs
