"""A workspace seen before a run: its summary in the robot frame, and hints in words where it
and the robot do not fit (a part over 10 m or under 1 cm, targets beyond any design's reach)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from core.ik import DEFAULT_EPSILON
from core.problem.problem import Evaluation, Problem
from core.problem.robot import Robot
from core.workspace import (
    MAX_POINTS,
    MAX_VOXELS,
    Geometry,
    Placement,
    Workspace,
    from_geometry,
    read_file,
    units_hint,
)

# A tip reached by the cube test may lie this much beyond the cube's half-diagonal (the
# kernel's floor of rounded coordinates); it keeps the reach bound on the safe side.
_ROUNDING = 1e-6  # cm


@dataclass(frozen=True)
class Reach:
    """How far the robot can reach compared with where the targets are.

    longest : cm, the longest reach of any design: every length at its upper bound (a tip
        is never farther from the base than the robot's length). nearest : cm, from the
        base to the nearest target. beyond : targets that no design can reach (farther than
        longest plus the distance at which a target counts as reached). n_targets : all.
    """

    longest: float
    nearest: float
    beyond: int
    n_targets: int

    @property
    def none_reachable(self) -> bool:
        return self.beyond == self.n_targets


def longest_reach(robot: Robot) -> float:
    """cm: the sum of every length of the robot, the free ones at their upper bounds."""
    lengths = np.array(robot.lengths, dtype=np.float64)
    for (j, p), hi in zip(robot.free, robot.upper, strict=True):
        lengths[j, p] = hi
    return float(lengths.sum())


def reach(robot: Robot, workspace: Workspace, epsilon: float = DEFAULT_EPSILON) -> Reach:
    """The reach bound of robot over workspace; epsilon : cm, the IK tolerance (a target
    counts as reached within epsilon of its centre, or anywhere in its cube for a mesh)."""
    d = np.linalg.norm(workspace.points - np.asarray(robot.base_position), axis=1)
    beyond = int(np.count_nonzero(beyond_reach(robot, workspace, epsilon)))
    return Reach(longest_reach(robot), float(d.min()), beyond, workspace.n_targets)


def beyond_reach(robot: Robot, workspace: Workspace, epsilon: float = 1.0) -> np.ndarray:
    """(n,) bool: the targets no design of robot can reach (farther from the base than its
    longest reach plus the distance at which a target counts as reached)."""
    d = np.linalg.norm(workspace.points - np.asarray(robot.base_position), axis=1)
    slack = float(epsilon)
    if workspace.index is not None:
        slack = max(slack, 0.5 * np.sqrt(3.0) * workspace.pitch)
    return np.asarray(d - slack - _ROUNDING > longest_reach(robot))


def extent(workspace: Workspace, geometry: Geometry | None = None) -> np.ndarray:
    """(3,) cm: the span of the placed file (geometry, when given) or else of the targets
    (for a mesh, of their cubes)."""
    if geometry is not None:
        used = geometry.vertices if geometry.faces is None else geometry.vertices[geometry.faces]
        used = used.reshape(-1, 3)
        return np.asarray(used.max(axis=0) - used.min(axis=0), dtype=np.float64)
    lo, hi = workspace.bounds
    pad = workspace.pitch if workspace.kind == "mesh" else 0.0
    return np.asarray(hi - lo + pad, dtype=np.float64)


def hints(
    workspace: Workspace,
    robot: Robot | None = None,
    *,
    geometry: Geometry | None = None,
    units: str | None = None,
    fmt: str | None = None,
    epsilon: float = DEFAULT_EPSILON,
    alpha: float | None = None,
) -> list[str]:
    """Warnings in words: the workspace is over 10 m or under 1 cm across, or some of its
    targets lie beyond the robot's longest reach. geometry : the file it was read from
    (its units and format); else units (None: unknown) and fmt say how it was read.
    epsilon : cm, the IK tolerance; alpha : the required reachability, percent."""
    if geometry is not None:
        units, fmt = geometry.units, geometry.format
    out = []
    size = extent(workspace, geometry)
    if workspace.n_targets > 1 or float(size.max()) > 0.0:
        hint = units_hint(size, units, fmt, None if robot is None else longest_reach(robot))
        if hint:
            out.append(hint.removeprefix("; "))
    if robot is not None:
        r = reach(robot, workspace, epsilon)
        if r.none_reachable:
            out.append(_unreachable(r, robot))
        elif r.beyond:
            text = (
                f"{r.beyond} of {r.n_targets} targets lie farther from the base than the "
                f"longest reach of any design ({r.longest:.4g} cm): no design reaches them"
            )
            share = 100.0 * (r.n_targets - r.beyond) / r.n_targets
            if alpha is not None and share < alpha:
                text += (
                    f"; at most {share:.1f} % of the targets can be reached, less than alpha "
                    f"({alpha:g} %), so no design can be feasible"
                )
            out.append(text)
    return out


def _unreachable(r: Reach, robot: Robot) -> str:
    base = ", ".join(f"{v:g}" for v in robot.base_position)
    return (
        f"no target can be reached: the nearest target is {r.nearest:.4g} cm from the "
        f"robot's base at ({base}), farther than the longest reach of any design, "
        f"{r.longest:.4g} cm (every length at its upper bound); check the workspace's "
        "units and translation, the base position or the length bounds"
    )


def check_reachable(problem: Problem) -> None:
    """ValueError when no design of the problem's robot can reach any of its targets."""
    r = reach(problem.robot, problem.workspace, problem.epsilon)
    if r.none_reachable:
        raise ValueError(_unreachable(r, problem.robot))


def check_feasible(problem: Problem, run_anyway: str) -> None:
    """ValueError when no design can be feasible: more targets lie beyond the longest reach
    of any design than alpha leaves out. run_anyway : how the caller's user overrides it
    (an option's or a field's name), quoted in the message."""
    r = reach(problem.robot, problem.workspace, problem.epsilon)
    share = 100.0 * (r.n_targets - r.beyond) / r.n_targets
    if share < problem.alpha:
        raise ValueError(
            f"no design can be feasible: {r.beyond} of {r.n_targets} targets lie farther "
            f"from the base than the longest reach of any design ({r.longest:.4g} cm), so at "
            f"most {share:.1f} % can be reached, less than alpha ({problem.alpha:g} %); "
            "lower alpha, move the workspace or the base, or raise the length bounds "
            f"({run_anyway} runs it anyway)"
        )


def unreached_reasons(problem: Problem, ev: Evaluation) -> dict[str, list[int]]:
    """Why each target ev did not reach was missed: "out_of_reach" (beyond the longest
    reach of any design), "constraints" (this design reaches it without the problem's
    approach cone and obstacles, not with them) or "design" (within reach, not reached by
    this design). Target indices per reason; costs one evaluation with constraints."""
    missed = np.flatnonzero(~ev.reached)
    far = beyond_reach(problem.robot, problem.workspace, problem.epsilon)[missed]
    out: dict[str, list[int]] = {
        "out_of_reach": missed[far].tolist(),
        "constraints": [],
        "design": [],
    }
    rest = missed[~far]
    if rest.size and problem.constraints is not None and problem.constraints.active:
        free = replace(problem, constraints=None).evaluate(ev.x, mode=ev.mode)
        blocked = free.reached[rest]
        out["constraints"] = rest[blocked].tolist()
        rest = rest[~blocked]
    out["design"] = rest.tolist()
    return out


def summary(
    workspace: Workspace,
    geometry: Geometry | None = None,
    *,
    units: str | None = None,
    fmt: str | None = None,
    placement: Placement | None = None,
    robot: Robot | None = None,
    epsilon: float = DEFAULT_EPSILON,
    alpha: float | None = None,
) -> dict[str, Any]:
    """What a preview shows, as JSON, in the robot frame, cm: the workspace's summary
    (targets, bounds, bodies, volume), the format, units and placement it was read with
    (from geometry, the file it came from, when given), its extent and the targets'
    centroid (their mean), the robot's base pose
    and reach when a robot is given, and the hints as warnings."""
    if geometry is not None:
        units, fmt, placement = geometry.units, geometry.format, geometry.placement
    out: dict[str, Any] = {
        **workspace.to_dict(),
        "format": fmt,
        "units": units,
        "stated_units": None if geometry is None else geometry.stated_units,
        "placement": placement.to_dict() if placement is not None else None,
        "extent": extent(workspace, geometry).tolist(),
        "centroid": workspace.points.mean(axis=0).tolist(),
        "base": None,
        "warnings": hints(
            workspace,
            robot,
            units=units,
            fmt=fmt,
            epsilon=epsilon,
            alpha=alpha,
            geometry=geometry,
        ),
    }
    if robot is not None:
        r = reach(robot, workspace, epsilon)
        out["base"] = {
            "position": robot.frame0[0].tolist(),
            "tangent": robot.frame0[1].tolist(),  # normalised
            "longest_reach": r.longest,
            "nearest_target": r.nearest,
            "beyond_reach": r.beyond,
        }
    return out


def sample(workspace: Workspace, n: int) -> list[list[float]]:
    """At most n of the workspace's targets, evenly spread over their order (all of them
    when there are no more than n): what a view draws of a large workspace."""
    k = workspace.n_targets
    if n <= 0:
        return []
    if k <= n:
        return workspace.points.tolist()
    pick = np.linspace(0, k - 1, n).round().astype(np.int64)
    return workspace.points[pick].tolist()


def place_file(
    data: bytes,
    name: str,
    pitch: float,
    placement: Placement | None = None,
    *,
    max_voxels: int = MAX_VOXELS,
    max_points: int = MAX_POINTS,
    robot: Robot | None = None,
    epsilon: float = DEFAULT_EPSILON,
    alpha: float | None = None,
    points: int = 0,
    surface: dict[str, Any] | None = None,
    mesh: int = 0,
) -> tuple[Workspace, np.ndarray | None, dict[str, Any]]:
    """A file's bytes placed, voxelised and summarised in one plain call (what the service
    runs for an upload, a preview and a job on an uploaded file): the workspace, the (K, 3)
    approach directions a point file gives its targets (robot frame; None without) and its
    summary (see summary), with up to points of its targets under "points".
    name : the file's name (the format when the content does not tell; the label).
    surface : the keyword arguments of core.workspace.from_surface (spacing, normal,
    max_angle, box, seed) for targets on the mesh's surface; the directions are then
    their outward normals, and the summary adds "normals", those of the targets under
    "points"; a point file's own directions are added as "directions" likewise.
    mesh : with a mesh file, add its placed triangles under "mesh" ({vertices, faces},
    robot frame, cm) when it has at most this many, else its convex hull's (a view's
    outline of an obstacle); 0: none. Raises ValueError with a user-facing message for a
    bad file or placement."""
    from core.workspace import from_surface

    geometry = read_file(data, placement, name=name)
    directions = geometry.directions
    if surface is not None:
        ws, directions = from_surface(
            geometry, pitch=pitch, max_points=max_points, label=name, **surface
        )
    else:
        ws = from_geometry(geometry, pitch, max_voxels, max_points, label=name)
    info = summary(ws, geometry, robot=robot, epsilon=epsilon, alpha=alpha)
    info["points"] = sample(ws, points)
    if directions is not None:
        # the outward normals (or a point file's directions) of the same targets, for a
        # view's approach arrows
        k, n = ws.n_targets, points
        pick = np.arange(k) if k <= n else np.linspace(0, k - 1, max(n, 0)).round()
        picked = directions[pick.astype(np.int64)].tolist() if n > 0 else []
        info["normals" if surface is not None else "directions"] = picked
    if mesh > 0 and geometry.faces is not None:
        info["mesh"] = view_mesh(geometry, mesh)
    return ws, directions, info


def view_mesh(geometry: Geometry, max_faces: int) -> dict[str, list[list[float]]] | None:
    """A mesh file's placed triangles for a view, {vertices, faces}; its convex hull's when
    it has more than max_faces (an outline), None when even that has more."""
    assert geometry.faces is not None
    vertices, faces = geometry.vertices, geometry.faces
    if len(faces) > max_faces:
        hull = geometry.mesh.convex_hull
        vertices, faces = np.asarray(hull.vertices), np.asarray(hull.faces)
        if len(faces) > max_faces:
            return None
    return {"vertices": vertices.tolist(), "faces": faces.tolist()}
