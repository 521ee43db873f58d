"""The robot a problem designs: an m-joint chain whose free lengths form the design vector.

Its own module so that the problem and the reachability under task constraints (which needs
the robot's type) both import it without importing each other."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from core.kinematics import base_frame

PARTS = ("b", "s", "t")  # base, spine, top: the columns of a (m, 3) lengths array


@dataclass(frozen=True)
class Robot:
    """An m-joint robot whose free lengths form the design vector.

    lengths : (m, 3) cm, [base, spine, top] per joint; entries listed in ``free`` are
    overwritten by the design vector, the others are fixed.
    free : ((joint, part), ...) zero-based joint and part (0 base, 1 spine, 2 top), in
    design-vector order; lower, upper : bounds of each free length, cm.
    r_min : (m,) minimum bend radius per joint, cm.
    payload, joint_masses : kg; gravity : m/s^2 (used by the torque objective).
    """

    lengths: tuple[tuple[float, float, float], ...]
    free: tuple[tuple[int, int], ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    r_min: tuple[float, ...]
    base_position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_tangent: tuple[float, float, float] = (0.0, 0.0, 1.0)
    base_normal: tuple[float, float, float] = (1.0, 0.0, 0.0)
    payload: float = 1.0
    joint_masses: tuple[float, ...] | None = None
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self) -> None:
        m = len(self.lengths)
        if m < 1 or any(len(row) != 3 for row in self.lengths):
            raise ValueError("lengths must be (m, 3) [base, spine, top] rows with m >= 1")
        if len(self.r_min) != m or any(not (r > 0 and np.isfinite(r)) for r in self.r_min):
            raise ValueError(f"r_min must hold {m} positive finite radii (cm)")
        if not self.free:
            raise ValueError("a robot needs at least one free length")
        if len(set(self.free)) != len(self.free):
            raise ValueError("free lengths must not repeat")
        for j, p in self.free:
            if not (0 <= j < m and 0 <= p < 3):
                raise ValueError(f"free length ({j}, {p}) is not a joint part of this robot")
        if len(self.lower) != len(self.free) or len(self.upper) != len(self.free):
            raise ValueError("lower and upper need one bound per free length")
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("bounds must be finite")
        for name, a, b in zip(self.names, lo, hi, strict=True):
            if a < 0:
                raise ValueError(f"lower bound of {name} must be >= 0 cm, got {a}")
            if a > b:
                raise ValueError(f"bounds of {name}: lower {a} > upper {b}")
        if self.joint_masses is not None and len(self.joint_masses) != m:
            raise ValueError(f"joint_masses must hold {m} masses (kg)")
        base_frame(self.base_position, self.base_tangent, self.base_normal)  # validates

    @property
    def m(self) -> int:
        return len(self.lengths)

    @property
    def names(self) -> list[str]:
        """Design variable names as in the paper: l_b1, l_s1, ..., l_t3."""
        return [f"l_{PARTS[p]}{j + 1}" for j, p in self.free]

    @cached_property
    def frame0(self) -> np.ndarray:
        """(4, 3) base frame (core.kinematics.base_frame), built once: every evaluation
        reads it. Treat it as read-only."""
        return base_frame(self.base_position, self.base_tangent, self.base_normal)

    @property
    def masses(self) -> np.ndarray:
        return np.ones(self.m) if self.joint_masses is None else np.asarray(self.joint_masses)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.lower, dtype=float), np.asarray(self.upper, dtype=float)

    def check_design(self, design, what: str = "default_design") -> tuple[float, ...]:
        """design as a tuple of floats; ValueError naming ``what`` unless it holds one
        finite length within its bounds per free length."""
        x = tuple(float(v) for v in design)
        if len(x) != len(self.free):
            raise ValueError(
                f"{what} has {len(x)} lengths; the robot has {len(self.free)} free "
                f"lengths ({', '.join(self.names)})"
            )
        lo, hi = self.bounds
        for name, v, a, b in zip(self.names, x, lo, hi, strict=True):
            if not (np.isfinite(v) and a <= v <= b):
                raise ValueError(f"{what}: {name} = {v:g} lies outside [{a:g}, {b:g}]")
        return x

    def lengths_of(self, x) -> np.ndarray:
        """(m, 3) lengths of design x ((n_free,) cm)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (len(self.free),):
            raise ValueError(
                f"design must have {len(self.free)} lengths {self.names}, got {x.size}"
            )
        if not np.all(np.isfinite(x)):
            raise ValueError("design lengths must be finite")
        out = np.array(self.lengths, dtype=float)
        for (j, p), v in zip(self.free, x, strict=True):
            out[j, p] = v
        return out
