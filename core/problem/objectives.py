"""The objectives a design is scored by, defined once: name, unit, and the cheap vectorised form
that select generation screens candidates with (docs/METHOD.md, "Objectives")."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np

ObjectiveName = Literal["total_length", "total_min_torque"]
DEFAULT_OBJECTIVE: ObjectiveName = "total_length"


def total_length(X: np.ndarray) -> np.ndarray:
    """(k,) sums of the free lengths of (k, n) designs, cm."""
    return np.asarray(X, dtype=float).sum(axis=1)


@dataclass(frozen=True)
class ObjectiveKind:
    """One objective. ``vectorised`` maps (k, n) designs to (k,) values without evaluating
    reachability; it exists only for objectives cheap enough to screen candidates, so the
    select variants of the optimisers apply exactly when it is not None."""

    name: str
    unit: str
    description: str
    vectorised: Callable[[np.ndarray], np.ndarray] | None = None

    @property
    def select_applies(self) -> bool:
        return self.vectorised is not None


OBJECTIVES: dict[str, ObjectiveKind] = {
    o.name: o
    for o in (
        ObjectiveKind("total_length", "cm", "the sum of the free design lengths", total_length),
        ObjectiveKind(
            "total_min_torque",
            "N m",
            "the sum over targets of the least total joint torque that reaches each",
        ),
    )
}
assert tuple(OBJECTIVES) == get_args(ObjectiveName)


def objective_kind(name: str) -> ObjectiveKind:
    """The objective called name; ValueError naming the choices otherwise."""
    try:
        return OBJECTIVES[name]
    except KeyError:
        raise ValueError(
            f"objective must be one of {', '.join(OBJECTIVES)}, got {name!r}"
        ) from None
