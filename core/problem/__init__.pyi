"""Design problems: the robot and its design vector, the problem (workspace, objective,
penalty fitness), the objectives, the cheap previews of a problem, and the built-in problems
(builtins)."""

from .objectives import (
    DEFAULT_OBJECTIVE,
    OBJECTIVES,
    ObjectiveKind,
    ObjectiveName,
    objective_kind,
)
from .preview import (
    check_feasible,
    check_reachable,
    hints,
    place_file,
    summary,
    unreached_reasons,
)
from .problem import DEFAULT_SIGMA, Evaluation, Problem
from .robot import PARTS, Robot

__all__ = [
    "DEFAULT_OBJECTIVE",
    "DEFAULT_SIGMA",
    "OBJECTIVES",
    "PARTS",
    "Evaluation",
    "ObjectiveKind",
    "ObjectiveName",
    "Problem",
    "Robot",
    "check_feasible",
    "check_reachable",
    "hints",
    "objective_kind",
    "place_file",
    "summary",
    "unreached_reasons",
]
