"""Reachability of a design's workspace: the hybrid sampled-FK-plus-IK estimate (hybrid) and
the same estimate under task constraints (constrained)."""

from .constrained import ConstrainedTask, keep_constraints
from .hybrid import (
    DEFAULT_ALPHA,
    DEFAULT_IK_BAND_LOW,
    MARGIN,
    MODES,
    PAPER_MODE,
    PLAIN,
    PositionTask,
    Reachability,
    estimate,
    fk_hits,
    in_target,
    replay_certificates,
)

__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_IK_BAND_LOW",
    "MARGIN",
    "MODES",
    "PAPER_MODE",
    "PLAIN",
    "ConstrainedTask",
    "PositionTask",
    "Reachability",
    "estimate",
    "fk_hits",
    "in_target",
    "keep_constraints",
    "replay_certificates",
]
