"""Problem specs: the validated, JSON/YAML form of a problem (robot, workspace, placement,
obstacles, approach) and its loaders."""

from .limits import (
    ID_PATTERN,
    Alpha,
    Epsilon,
    FileResolver,
    Generations,
    Objective,
    Pitch,
    Population,
    Seed,
    WorkspaceResolver,
)
from .load import format_validation_error, load_spec, problem_from_arg, spec_from_arg
from .obstacle import ObstacleSpec
from .placement import PLACEMENT_FIELDS, ApproachSpec, BoxSpec, PlacementSpec
from .problem import ProblemSpec
from .robot import JointSpec, LengthSpec, RobotSpec
from .workspace import FacesSpec, SurfaceSpec, WorkspaceSpec

__all__ = [
    "ID_PATTERN",
    "PLACEMENT_FIELDS",
    "Alpha",
    "ApproachSpec",
    "BoxSpec",
    "Epsilon",
    "FacesSpec",
    "FileResolver",
    "Generations",
    "JointSpec",
    "LengthSpec",
    "Objective",
    "ObstacleSpec",
    "Pitch",
    "PlacementSpec",
    "Population",
    "ProblemSpec",
    "RobotSpec",
    "Seed",
    "SurfaceSpec",
    "WorkspaceResolver",
    "WorkspaceSpec",
    "format_validation_error",
    "load_spec",
    "problem_from_arg",
    "spec_from_arg",
]
