"""Workspaces: the targets a robot must reach, from a voxelised closed mesh or from a point
list, and the constructors that make them (docs/METHOD.md, Workspaces and voxelisation)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from numpy.typing import ArrayLike

from .formats import Geometry, read_file
from .inside import body_count, closed_volume, inside_grid
from .limits import (
    DEFAULT_PITCH,
    MAX_CELLS,
    MAX_COLUMN_TESTS,
    MAX_POINTS,
    MAX_VOXELS,
    MIN_EXTENT,
    check_cells,
    check_coords,
    check_pitch,
    column_tests,
    grid_shape,
)
from .placement import Placement, unit_readings, units_hint
from .units import DEFAULT_UNITS, UNITS


@dataclass(frozen=True, eq=False)
class Workspace:
    """The targets a robot must reach, with the grid they live on.

    points : (K, 3) float64 target points, cm. For an STL: centres of the grid cubes whose
        centre lies inside the mesh, in C order of (ix, iy, iz).
    pitch : voxel edge, cm (for point lists only used for seeding).
    origin : (3,) float64 grid anchor, cm: the mesh bounding box's minimum corner; for point
        lists points.min(axis=0) - pitch / 2.
    index : (K, 3) int64 grid cell of each target (centre = origin + (index + 0.5) * pitch)
        for STL workspaces; None for point lists.
    shape : (nx, ny, nz) grid dimensions.
    kind : "mesh" or "points".
    source : where the workspace came from (file path, "bytes", "points", a built-in name).
    bodies : number of disjoint closed bodies (0 for point lists).
    volume : mesh volume, cm^3 (0 for point lists).
    """

    points: np.ndarray = field(repr=False)
    pitch: float
    origin: np.ndarray
    index: np.ndarray | None = field(repr=False)
    shape: tuple[int, int, int]
    kind: str
    source: str
    bodies: int = 0
    volume: float = 0.0
    _bounds: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Arrays are shared between jobs and workers: make accidental mutation an error.
        pts = np.ascontiguousarray(self.points, dtype=np.float64)
        pts.setflags(write=False)
        org = np.ascontiguousarray(self.origin, dtype=np.float64).reshape(3)
        org.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "origin", org)
        if self.index is not None:
            idx = np.ascontiguousarray(self.index, dtype=np.int64)
            idx.setflags(write=False)
            object.__setattr__(self, "index", idx)
        object.__setattr__(self, "shape", tuple(int(s) for s in self.shape))
        # every way in (constructors, a stored workspace) meets the same limits
        check_pitch(self.pitch)
        check_coords(pts, "target")
        check_cells([float(n) for n in self.shape], self.pitch, MAX_CELLS, "workspace")
        bounds = np.stack([pts.min(axis=0), pts.max(axis=0)])
        bounds.setflags(write=False)
        object.__setattr__(self, "_bounds", bounds)

    @property
    def n_targets(self) -> int:
        """Number of targets K."""
        return int(self.points.shape[0])

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) min and max corner of the target points, cm."""
        return self._bounds

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly summary (no points)."""
        return {
            "kind": self.kind,
            "source": self.source,
            "n_targets": self.n_targets,
            "pitch": float(self.pitch),
            "bounds": self.bounds.tolist(),
            "bodies": int(self.bodies),
            "volume": float(self.volume),
        }

    @classmethod
    def from_stl(
        cls,
        source: str | os.PathLike[str] | bytes,
        pitch: float = DEFAULT_PITCH,
        max_voxels: int = MAX_VOXELS,
        max_cells: int = MAX_CELLS,
        *,
        label: str | None = None,
    ) -> Workspace:
        """See :func:`from_stl`."""
        return from_stl(source, pitch, max_voxels, max_cells, label=label)

    @classmethod
    def from_mesh(
        cls,
        mesh: trimesh.Trimesh,
        pitch: float = DEFAULT_PITCH,
        max_voxels: int = MAX_VOXELS,
        max_cells: int = MAX_CELLS,
        *,
        label: str = "mesh",
    ) -> Workspace:
        """See :func:`from_mesh`."""
        return from_mesh(mesh, pitch, max_voxels, max_cells, label=label)

    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        pitch: float = DEFAULT_PITCH,
        max_points: int = MAX_POINTS,
        *,
        label: str | None = None,
    ) -> Workspace:
        """See :func:`from_points`."""
        return from_points(points, pitch, max_points, label=label)


# ----------------------------------------------------------------------------- constructors


def from_file(
    source: str | os.PathLike[str] | bytes,
    pitch: float = DEFAULT_PITCH,
    placement: Placement | None = None,
    max_voxels: int = MAX_VOXELS,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    name: str | None = None,
    label: str | None = None,
    fmt: str | None = None,
) -> Workspace:
    """The workspace of a mesh file (voxelised at pitch cm after its placement) or of a
    CSV point file (its placed points). See :func:`read_file` and :func:`from_mesh`."""
    check_pitch(pitch)
    geometry = read_file(source, placement, name=name, fmt=fmt)
    return from_geometry(geometry, pitch, max_voxels, max_points, max_cells, label=label)


def from_geometry(
    geometry: Geometry,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
) -> Workspace:
    """The workspace of a file read by :func:`read_file`: a mesh voxelised at pitch cm on
    a grid anchored at the placed mesh's bounding box (as :func:`from_mesh`), or a point
    file's points (as :func:`from_points`). label : default the file's name."""
    label = label or geometry.name
    if geometry.faces is None:
        return from_points(geometry.vertices, pitch, max_points, max_cells, label=label)
    return _voxelised(
        geometry.vertices,
        geometry.faces,
        geometry.mesh,
        pitch,
        max_voxels,
        max_cells,
        label=label,
        fmt=geometry.format,
        units=geometry.units,
    )


def from_stl(
    source: str | os.PathLike[str] | bytes,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
    placement: Placement | None = None,
) -> Workspace:
    """Voxelise an STL (binary or ASCII) given as a path or as the file's bytes.

    pitch : voxel edge, cm. max_voxels : limit on targets; max_cells : limit on grid cells
    (checked before anything is allocated). label overrides ``source`` (default: the path,
    or "bytes"). placement : where the file sits (default: as it is, in cm). Raises
    ValueError with a user-facing message on any bad input.
    """
    return from_file(
        source, pitch, placement, max_voxels, MAX_POINTS, max_cells, label=label, fmt="stl"
    )


def from_mesh(
    mesh: trimesh.Trimesh,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_cells: int = MAX_CELLS,
    *,
    label: str = "mesh",
    placement: Placement | None = None,
) -> Workspace:
    """Voxelise a watertight trimesh (its numbers in cm, or placed by placement) at
    ``pitch``; same checks as :func:`from_stl`."""
    check_pitch(pitch)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    units = None
    if placement is not None and not placement.is_identity:
        if not np.all(np.isfinite(vertices)):
            raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
        vertices = placement.apply(vertices)
        units = placement.units or DEFAULT_UNITS
    return _voxelised(vertices, faces, mesh, pitch, max_voxels, max_cells, label=label, units=units)


# a part over a metre across that overflows the voxel count may be read in the wrong units
LARGE = 100.0  # cm


def _voxelised(
    vertices: np.ndarray,
    faces: np.ndarray,
    topology: trimesh.Trimesh,
    pitch: float,
    max_voxels: int,
    max_cells: int,
    *,
    label: str,
    fmt: str | None = None,
    units: str | None = None,
) -> Workspace:
    """The targets of a closed mesh in the robot frame (vertices (V, 3) cm). units : the
    unit its file was read in, for the hints in the messages (None: as given, in cm)."""
    check_pitch(pitch)
    volume = closed_volume(vertices, faces, topology, fmt, units)
    used = np.unique(faces)
    lo = vertices[used].min(axis=0)
    hi = vertices[used].max(axis=0)
    extent = hi - lo
    hint = units_hint(extent, units or DEFAULT_UNITS, fmt)
    try:
        shape = grid_shape(extent, pitch, max_cells)
    except ValueError as exc:
        raise ValueError(f"{exc}{hint}") from None
    tests = column_tests(vertices, faces, lo, pitch, shape)
    if tests > MAX_COLUMN_TESTS:
        raise ValueError(
            f"mesh too costly to voxelise at pitch {pitch:g} cm: its triangles span "
            f"{tests:.3g} grid columns in all, more than the limit of {MAX_COLUMN_TESTS:.3g} "
            f"(large flat faces at a fine pitch); use a coarser pitch or a smaller mesh{hint}"
        )
    inside = inside_grid(vertices, faces, lo, pitch, shape)
    index = np.argwhere(inside).astype(np.int64)
    if len(index) == 0:
        raise ValueError(
            f"no voxel centre lies inside the mesh at pitch {pitch:g} cm "
            f"(extent {extent[0]:g} x {extent[1]:g} x {extent[2]:g} cm): use a finer "
            f"pitch{hint}"
        )
    if len(index) > max_voxels:
        size = float(extent.max())
        if not hint and fmt != "step" and (units or DEFAULT_UNITS) in UNITS and size > LARGE:
            # a part of a likely size read in too large a unit (mm read as cm) also overflows:
            # name the readings that would fit, before the pitch
            fixes = unit_readings(
                extent,
                units or DEFAULT_UNITS,
                lambda s: s >= MIN_EXTENT and len(index) * (s / size) ** 3 <= max_voxels,
            )
            if fixes:
                raise ValueError(
                    f"too many voxels: {len(index)} targets at pitch {pitch:g} cm exceed the "
                    f"limit of {max_voxels}: if the file's numbers are in other units, set "
                    f"{' or '.join(fixes)}; else use a coarser pitch"
                )
        raise ValueError(
            f"too many voxels: {len(index)} targets at pitch {pitch:g} cm exceed the limit "
            f"of {max_voxels}; use a coarser pitch{hint}"
        )
    points = lo + (index + 0.5) * pitch
    return Workspace(
        points=points,
        pitch=float(pitch),
        origin=lo,
        index=index,
        shape=shape,
        kind="mesh",
        source=label,
        bodies=body_count(faces),
        volume=volume,
    )


def from_points(
    points: ArrayLike,
    pitch: float = DEFAULT_PITCH,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
    placement: Placement | None = None,
) -> Workspace:
    """Workspace of explicit targets: points (K, 3) cm (or in placement's units, placed by
    it), finite, within MAX_COORD, 1 <= K <= max_points; the grid (pitch cm) that
    reachability seeds IK from is limited to max_cells cells with its margin."""
    check_pitch(pitch)
    try:
        pts = np.array(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError("points must have shape (K, 3) and contain numbers") from exc
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 1:
        raise ValueError(f"points must have shape (K, 3) with K >= 1, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite (no NaN or inf)")
    if len(pts) > max_points:
        raise ValueError(f"too many points: {len(pts)} exceed the limit of {max_points}")
    if placement is not None and not placement.is_identity:
        pts = placement.apply(pts)
    check_coords(pts, "point")
    origin = pts.min(axis=0) - 0.5 * pitch
    # Cells [origin + i * pitch, origin + (i + 1) * pitch) covering every point; counted in
    # floats and checked before any integer grid exists.
    n = np.floor((pts.max(axis=0) - origin) / pitch) + 1
    check_cells([float(v) for v in n], pitch, max_cells, "the seeding grid of these points")
    shape = n.astype(np.int64)
    return Workspace(
        points=pts,
        pitch=float(pitch),
        origin=origin,
        index=None,
        shape=(int(shape[0]), int(shape[1]), int(shape[2])),
        kind="points",
        source=label or "points",
        bodies=0,
        volume=0.0,
    )
