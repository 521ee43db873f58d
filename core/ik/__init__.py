"""Inverse kinematics: the tip onto a target cell by position (position) and by position and
approach direction with obstacle clearance (oriented)."""

from .oriented import WEIGHT, OrientedIKSolution, constrained_ik, tip_tangent_jacobian_into
from .position import DEFAULT_EPSILON, IKSolution, position_ik

__all__ = [
    "DEFAULT_EPSILON",
    "WEIGHT",
    "IKSolution",
    "OrientedIKSolution",
    "constrained_ik",
    "position_ik",
    "tip_tangent_jacobian_into",
]
