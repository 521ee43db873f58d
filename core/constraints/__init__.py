"""Task constraints: approach cones at the targets and obstacle clearance of the centre line
(distance fields, exact distances), the compiled checks the reachability estimate calls."""

from .obstacles import (
    DEFAULT_CLEARANCE,
    MAX_OBSTACLES,
    Approach,
    DistanceField,
    Obstacle,
    Obstacles,
    TaskConstraints,
    centerline_points,
    config_clear,
    no_geometry,
    point_triangle_sq,
    tip_tangents,
)

__all__ = [
    "DEFAULT_CLEARANCE",
    "MAX_OBSTACLES",
    "Approach",
    "DistanceField",
    "Obstacle",
    "Obstacles",
    "TaskConstraints",
    "centerline_points",
    "config_clear",
    "no_geometry",
    "point_triangle_sq",
    "tip_tangents",
]
