"""Reachability of a design's workspace: the hybrid sampled-FK-plus-IK estimate (hybrid) and
the same estimate under task constraints (constrained)."""

from .constrained import ConstrainedTask, estimate_constrained, keep_constraints
from .hybrid import (
    MARGIN,
    MODES,
    PLAIN,
    PositionTask,
    Reachability,
    estimate,
    fk_hits,
    in_target,
    replay_certificates,
)

__all__ = [
    "MARGIN",
    "MODES",
    "PLAIN",
    "ConstrainedTask",
    "PositionTask",
    "Reachability",
    "estimate",
    "estimate_constrained",
    "fk_hits",
    "in_target",
    "keep_constraints",
    "replay_certificates",
]
