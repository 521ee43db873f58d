"""Approach cones: each target's direction and the largest angle the tip tangent may make with
it (docs/METHOD.md, "Task constraints")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class Approach:
    """Approach directions of a workspace's targets.

    directions : (K, 3) unit vectors aligned with the workspace's targets (the tool's
    direction of travel into each target); max_angle : degrees in (0, 180].
    """

    directions: np.ndarray = field(repr=False)
    max_angle: float

    def __post_init__(self) -> None:
        d = np.array(self.directions, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] < 1:
            raise ValueError(f"approach directions must have shape (K, 3), got {d.shape}")
        norm = np.linalg.norm(d, axis=1)
        if not (np.all(np.isfinite(d)) and np.all(norm >= 1e-9)):
            raise ValueError("approach directions must be finite non-zero vectors")
        d = np.ascontiguousarray(d / norm[:, None])
        d.setflags(write=False)
        object.__setattr__(self, "directions", d)
        if not (0.0 < float(self.max_angle) <= 180.0):
            raise ValueError(f"max_angle must lie in (0, 180] degrees, got {self.max_angle}")
        object.__setattr__(self, "max_angle", float(self.max_angle))

    @classmethod
    def uniform(cls, direction, max_angle: float, n_targets: int) -> Approach:
        """The same direction (3,) for all n_targets targets."""
        d = np.asarray(direction, dtype=float).reshape(3)
        return cls(np.tile(d, (n_targets, 1)), max_angle)

    @property
    def n_targets(self) -> int:
        return int(self.directions.shape[0])

    @property
    def cos_max(self) -> float:
        """cos(max_angle): a tangent t passes when t . d >= cos_max."""
        return math.cos(math.radians(self.max_angle))

    def angles(self, tangents: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(P,) degrees between unit tangents (P, 3) and the directions of targets (P,)."""
        c = np.einsum("ij,ij->i", np.asarray(tangents, dtype=float), self.directions[targets])
        return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))

    def ok(self, tangents: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(P,) bool: each unit tangent lies within max_angle of its target's direction."""
        tangents = np.asarray(tangents, dtype=float)
        c = np.einsum("ij,ij->i", tangents, self.directions[targets])
        return (c >= self.cos_max) & np.all(np.isfinite(tangents), axis=1)

    def to_dict(self) -> dict:
        return {"max_angle": self.max_angle, "n_targets": self.n_targets}
