"""Surface workspaces: targets sampled evenly on a placed mesh's faces, each with the outward
normal of its face, optionally only on the faces a normal cone and a box select
(docs/METHOD.md, Surface targets)."""

from __future__ import annotations

import math

import numpy as np
import trimesh
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from .formats import Geometry
from .inside import closed_volume
from .limits import DEFAULT_PITCH, MAX_CELLS, MAX_POINTS
from .model import Workspace, from_points

MIN_SPACING = 0.1  # cm
MAX_SPACING = 100.0  # cm
# raw samples (uniform by area) drawn per spacing^2 of selected area before the ones closer
# than the spacing to an earlier kept one are dropped (enough to nearly fill the surface)
OVERSAMPLE = 4.0
# targets per spacing^2 of area this sampling leaves, rounded up (measured on a plate: about
# 0.53; a hexagonal packing would hold 1.15): a count estimated above the cap is refused
# before any sampling, the exact count after it
DENSITY = 0.6


def from_surface(
    geometry: Geometry,
    spacing: float,
    *,
    normal: ArrayLike | None = None,
    max_angle: float | None = None,
    box: ArrayLike | None = None,
    seed: int = 0,
    pitch: float = DEFAULT_PITCH,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    label: str | None = None,
    where: str = "surface",
) -> tuple[Workspace, np.ndarray]:
    """(a point workspace of targets on the placed closed mesh's surface, about spacing cm
    apart and none closer, its (K, 3) unit outward face normals, robot frame).

    normal, max_angle : keep only the faces whose outward normal lies within max_angle
    degrees of normal (robot frame). box : (2, 3) min and max corner, cm, robot frame: keep
    only the targets inside it. seed : the sampling's seed (same inputs, same targets).
    pitch : the seeding grid of the point workspace. Raises ValueError naming the filter that
    left nothing, or a count above max_points."""
    if not (MIN_SPACING <= float(spacing) <= MAX_SPACING):
        raise ValueError(
            f"{where}.spacing must lie in [{MIN_SPACING:g}, {MAX_SPACING:g}] cm, got {spacing:g}"
        )
    if geometry.faces is None:
        raise ValueError(
            f"{where}: {geometry.name} is a point file, not a mesh: surface targets are "
            "sampled on a mesh's faces (give a mesh file, or leave surface out to use the "
            "points as targets)"
        )
    vertices, faces = geometry.vertices, geometry.faces
    mesh = geometry.mesh
    closed_volume(vertices, faces, mesh, geometry.format, geometry.units)  # outward needs a solid
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(cross, axis=1)
    keep = area2 > 0.0
    normals = np.zeros_like(cross)
    normals[keep] = cross[keep] / area2[keep, None]
    # consistently oriented (checked): the signed volume tells whether the winding faces out
    if np.einsum("ij,ij->", tri[:, 0] - vertices.min(axis=0), cross) < 0.0:
        normals = -normals
    total = int(keep.sum())
    if normal is not None:
        axis = np.asarray(normal, dtype=np.float64).reshape(3)
        axis = axis / np.linalg.norm(axis)
        angle = 180.0 if max_angle is None else float(max_angle)
        keep &= normals @ axis >= math.cos(math.radians(angle)) - 1e-12
        if not keep.any():
            nearest = float(np.degrees(np.arccos(np.clip(normals[area2 > 0] @ axis, -1, 1))).min())
            raise ValueError(
                f"{where}.faces: no face of the part has its outward normal within "
                f"{angle:g} degrees of normal {_vec(axis)} (the closest is {nearest:.3g} "
                f"degrees off): widen faces.max_angle or change faces.normal"
            )
    lo = hi = None
    if box is not None:
        lo, hi = np.asarray(box, dtype=np.float64).reshape(2, 3)
        # faces whose bounding box meets the box (the targets are then kept inside it)
        keep &= np.all(tri.max(axis=1) >= lo, axis=1) & np.all(tri.min(axis=1) <= hi, axis=1)
        if not keep.any():
            by = "kept by faces.normal " if normal is not None else ""
            raise ValueError(
                f"{where}.faces.box {_vec(lo)} to {_vec(hi)} cm meets none of the {total} "
                f"faces {by}of the part (placed bounds {_vec(vertices.min(axis=0))} to "
                f"{_vec(vertices.max(axis=0))} cm): the box is in the robot frame, cm"
            )
    selected = np.flatnonzero(keep)
    area = 0.5 * float(area2[selected].sum())
    estimate = DENSITY * area / float(spacing) ** 2
    if estimate > max_points:
        raise ValueError(
            f"{where}: about {estimate:,.0f} targets at spacing {spacing:g} cm on "
            f"{area:.4g} cm^2 of faces, more than the limit of {max_points}; use a larger "
            f"spacing (at least {math.sqrt(DENSITY * area / max_points):.3g} cm) or "
            "select fewer faces"
        )
    part = trimesh.Trimesh(vertices=vertices, faces=faces[selected], process=False)
    count = max(1, math.ceil(OVERSAMPLE * area / float(spacing) ** 2))
    points, index = trimesh.sample.sample_surface(part, count, seed=int(seed))
    points, index = _thinned(np.asarray(points, dtype=np.float64), index, float(spacing))
    face = selected[np.asarray(index, dtype=np.int64)]
    if lo is not None and hi is not None:
        inside = np.all((points >= lo) & (points <= hi), axis=1)
        if not inside.any():
            raise ValueError(
                f"{where}.faces.box {_vec(lo)} to {_vec(hi)} cm holds no sample of the faces "
                f"it meets at spacing {spacing:g} cm: enlarge the box or use a finer spacing"
            )
        points, face = points[inside], face[inside]
    if len(points) > max_points:
        raise ValueError(
            f"{where}: {len(points)} targets at spacing {spacing:g} cm, more than the limit "
            f"of {max_points}; use a larger spacing or select fewer faces"
        )
    ws = from_points(points, pitch, max_points, max_cells, label=label or geometry.name)
    out = np.ascontiguousarray(normals[face])
    out.setflags(write=False)
    return ws, out


def _thinned(points: np.ndarray, index: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The candidates kept by dart throwing in their (random) order: each one kept unless an
    earlier kept one lies within radius (so no two kept points are closer than radius, and
    every dropped candidate has a kept one within radius)."""
    tree = cKDTree(points)
    dropped = np.zeros(len(points), dtype=bool)
    kept = []
    for i in range(len(points)):
        if not dropped[i]:
            kept.append(i)
            dropped[tree.query_ball_point(points[i], r=radius * (1.0 - 1e-9))] = True
    keep = np.array(kept, dtype=np.int64)
    return points[keep], np.asarray(index)[keep]


def _vec(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{float(x):.4g}" for x in v) + ")"
