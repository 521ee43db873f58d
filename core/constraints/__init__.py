"""Task constraints: approach directions and obstacle clearance, their compiled checks and the
exact replays every certificate must pass (docs/METHOD.md, "Task constraints").

Approach: target k with direction d_k and the problem's max_angle beta is reached only when,
besides the tip criterion, angle(t_tip, d_k) <= beta, t_tip being the robot's tangent at the
tip (after the last top). Kernels and replays compare cosines: t . d >= cos(beta).

Obstacles: a configuration is usable only when every point of its centre line, sampled at a
spacing of at most clearance / 2 from the base to the tip, lies at least ``clearance`` from
every obstacle. The sampled points are defined once (:func:`centerline_points` and the kernel
walk the same points in the same order): each base, spine and top piece of length L is cut into
ceil(L / spacing) equal arcs, and its points are the arcs' ends, after the robot's base point.

Only the unsigned distance to the obstacles' surfaces is needed. The base is checked to lie
outside every obstacle, and two consecutive sampled points are at most clearance / 2 apart
along the curve: if both are at least ``clearance`` from every surface, no surface point lies on
the curve between them, so the whole centre line stays on the base's side, outside.

The kernels read a :class:`DistanceField`: exact distances at the nodes of a grid around the
obstacles (capped far from them), interpolated trilinearly and lowered by half a cell diagonal.
The unsigned distance is 1-Lipschitz, so that is a lower bound everywhere, conservative by at
most sqrt(3) / 2 cells; a kernel may skip sampled points that a bound already covers (a point
d_k cm along the curve from one whose bound exceeds the clearance by d_k is clear). Every
certificate is then replayed with trimesh's exact point-triangle distances before it counts.
"""

from .approach import Approach
from .centerline import centerline_points, tip_tangents
from .distance import (
    DEFAULT_CLEARANCE,
    MAX_OBSTACLES,
    DistanceField,
    config_clear,
    point_triangle_sq,
)
from .obstacles import Obstacle, Obstacles, no_geometry
from .task import TaskConstraints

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
