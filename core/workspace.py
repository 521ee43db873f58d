"""Workspaces: target points from a voxelised watertight STL or from an explicit point list."""

from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh
from numba import njit
from numpy.typing import ArrayLike
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

DEFAULT_PITCH = 3.0  # cm
MIN_PITCH = 0.1  # cm
MAX_PITCH = 100.0  # cm
MAX_COORD = 10_000.0  # cm: bound on |x|, |y|, |z| of targets and mesh vertices (100 m)
MAX_VOXELS = 500_000
MAX_POINTS = 100_000
# Cells of a workspace's grid including the GRID_MARGIN cells per side that reachability pads
# it with: its lookup tables and their scans take about 15 bytes per cell (an int32 target
# id, an int64 sample and masks), so one evaluation allocates at most about 300 MB for them.
MAX_CELLS = 20_000_000
GRID_MARGIN = 3  # must be >= core.reachability.MARGIN (a test checks it)
# Column-by-triangle tests the voxeliser may do (the sum over triangles of the grid columns
# their xy bounding boxes cover): about half a second of work on one core.
MAX_COLUMN_TESTS = 50_000_000

# Binary STL record: normal, three vertices (float32 little-endian) and a uint16 attribute.
_STL_RECORD = np.dtype([("normal", "<f4", (3,)), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])

# Vertex and column xy are snapped to a lattice of 2**-20 cm at most (finer than any float
# noise we care about, coarse enough that float noise of a few ulps snaps to the same point).
# The lattice is coarsened for huge meshes so that |coordinates| stay below 2**29 and the edge
# functions (products of two differences) below 2**61: no int64 overflow.
_MAX_SNAP_EXP = 20
_MAX_SNAPPED = float(2**29)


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
        _check_pitch(self.pitch)
        _check_coords(pts, "target")
        _check_cells([float(n) for n in self.shape], self.pitch, MAX_CELLS, "workspace")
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


def from_stl(
    source: str | os.PathLike[str] | bytes,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
) -> Workspace:
    """Voxelise an STL (binary or ASCII) given as a path or as the file's bytes.

    pitch : voxel edge, cm. max_voxels : limit on targets; max_cells : limit on grid cells
    (checked before anything is allocated). label overrides ``source`` (default: the path,
    or "bytes"). Raises ValueError with a user-facing message on any bad input.
    """
    _check_pitch(pitch)
    if isinstance(source, bytes | bytearray | memoryview):
        data = bytes(source)
        name = "bytes"
    else:
        name = os.fspath(source)
        try:
            with open(name, "rb") as fh:
                data = fh.read()
        except OSError as exc:
            raise ValueError(f"cannot read STL file {name!r}: {exc.strerror or exc}") from exc
    vertices, faces = _parse_stl(data)
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
    _check_coords(vertices, "mesh vertex")
    # STL stores every triangle with its own vertices: merge them to recover the topology.
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    return from_mesh(mesh, pitch, max_voxels, max_cells, label=label or name)


def from_mesh(
    mesh: trimesh.Trimesh,
    pitch: float = DEFAULT_PITCH,
    max_voxels: int = MAX_VOXELS,
    max_cells: int = MAX_CELLS,
    *,
    label: str = "mesh",
) -> Workspace:
    """Voxelise a watertight trimesh (units cm) at ``pitch``; same checks as :func:`from_stl`."""
    _check_pitch(pitch)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        raise ValueError("mesh is empty: it has no triangles")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
    used = np.unique(faces)
    _check_coords(vertices[used], "mesh vertex")
    if not mesh.is_watertight:
        raise ValueError(
            "mesh is not watertight: every edge must be shared by exactly two triangles "
            "(close holes and merge duplicate vertices before uploading)"
        )
    if not mesh.is_winding_consistent:
        raise ValueError(
            "mesh faces are not consistently oriented: some triangles are flipped relative "
            "to their neighbours (fix the normals before uploading)"
        )
    lo = vertices[used].min(axis=0)
    hi = vertices[used].max(axis=0)
    extent = hi - lo
    # Divergence theorem about lo (a closed mesh's volume does not depend on the point; lo
    # keeps the products small). Computed here because trimesh warns on flat meshes.
    tri = vertices[faces] - lo
    volume = abs(float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])))) / 6.0
    # Relative test: a flat or collapsed mesh has a volume at rounding level of its size.
    if not volume > 1e-9 * float(extent.max()) ** 3 or float(extent.min()) <= 0.0:
        raise ValueError("mesh has zero volume: it is flat or degenerate")
    shape = _grid_shape(extent, pitch, max_cells)
    tests = column_tests(vertices, faces, lo, pitch, shape)
    if tests > MAX_COLUMN_TESTS:
        raise ValueError(
            f"mesh too costly to voxelise at pitch {pitch:g} cm: its triangles span "
            f"{tests:.3g} grid columns in all, more than the limit of {MAX_COLUMN_TESTS:.3g} "
            "(large flat faces at a fine pitch); use a coarser pitch or a smaller mesh"
        )
    inside = inside_grid(vertices, faces, lo, pitch, shape)
    index = np.argwhere(inside).astype(np.int64)
    if len(index) == 0:
        raise ValueError(
            f"no voxel centre lies inside the mesh at pitch {pitch:g} cm "
            f"(extent {extent[0]:g} x {extent[1]:g} x {extent[2]:g} cm): use a finer pitch"
        )
    if len(index) > max_voxels:
        raise ValueError(
            f"too many voxels: {len(index)} targets at pitch {pitch:g} cm exceed the limit "
            f"of {max_voxels}; use a coarser pitch"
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
        bodies=_body_count(faces),
        volume=volume,
    )


def from_points(
    points: ArrayLike,
    pitch: float = DEFAULT_PITCH,
    max_points: int = MAX_POINTS,
    max_cells: int = MAX_CELLS,
    *,
    label: str | None = None,
) -> Workspace:
    """Workspace of explicit targets: points (K, 3) cm, finite, within MAX_COORD,
    1 <= K <= max_points; the grid (pitch cm) that reachability seeds IK from is limited
    to max_cells cells with its margin."""
    _check_pitch(pitch)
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
    _check_coords(pts, "point")
    origin = pts.min(axis=0) - 0.5 * pitch
    # Cells [origin + i * pitch, origin + (i + 1) * pitch) covering every point; counted in
    # floats and checked before any integer grid exists.
    n = np.floor((pts.max(axis=0) - origin) / pitch) + 1
    _check_cells([float(v) for v in n], pitch, max_cells, "the seeding grid of these points")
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


# ----------------------------------------------------------------------------- helpers


def _check_pitch(pitch: float) -> None:
    try:
        ok = MIN_PITCH <= float(pitch) <= MAX_PITCH  # False for NaN
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"pitch must lie in [{MIN_PITCH:g}, {MAX_PITCH:g}] cm (got {pitch!r})")


def _check_coords(xyz: np.ndarray, what: str) -> None:
    """Every coordinate within +-MAX_COORD cm (the caller has checked they are finite)."""
    if xyz.size and not float(np.abs(xyz).max()) <= MAX_COORD:
        raise ValueError(
            f"{what} coordinates must lie within +-{MAX_COORD:g} cm "
            f"(got {float(np.abs(xyz).max()):.4g}; units are cm)"
        )


def grid_cells(shape: list[float] | tuple[int, ...]) -> float:
    """Cells of a grid of this shape with GRID_MARGIN cells of padding on every side, as a
    float (no overflow for absurd shapes)."""
    return math.prod(float(n) + 2 * GRID_MARGIN for n in shape)


def _check_cells(n: list[float], pitch: float, max_cells: int, what: str) -> None:
    cells = grid_cells(n)
    if not cells <= max_cells:
        raise ValueError(
            f"grid too large: {what} at pitch {pitch:g} cm has "
            f"{n[0]:.4g} x {n[1]:.4g} x {n[2]:.4g} cells ({cells:.3g} with its margin of "
            f"{GRID_MARGIN} per side), more than the limit of {max_cells}; use a coarser "
            "pitch or a smaller workspace (units are cm)"
        )


def _grid_shape(extent: np.ndarray, pitch: float, max_cells: int) -> tuple[int, int, int]:
    """ceil(extent / pitch) per axis (at least 1); raises before anything is allocated."""
    # The small slack keeps 30 / 3 = 10.000000000000002 from adding an empty layer.
    n = [max(1.0, math.ceil(float(e) / pitch - 1e-9)) for e in extent]
    _check_cells(n, pitch, max_cells, "the grid")
    return int(n[0]), int(n[1]), int(n[2])


def column_tests(
    vertices: np.ndarray,
    faces: np.ndarray,
    origin: np.ndarray,
    pitch: float,
    shape: tuple[int, int, int],
) -> float:
    """How many (triangle, grid column) pairs :func:`inside_grid` will test: the grid
    columns inside each triangle's xy bounding box, summed. Its cost is proportional."""
    xy = vertices[:, :2] - np.asarray(origin, dtype=np.float64)[:2]
    tri = xy[faces]  # (F, 3, 2)
    n = np.asarray(shape[:2], dtype=np.float64)
    # column centres (i + 0.5) * pitch, i in [0, n)
    first = np.clip(np.ceil(tri.min(axis=1) / pitch - 0.5), 0, n)
    last = np.clip(np.floor(tri.max(axis=1) / pitch - 0.5) + 1, 0, n)
    return float(np.prod(np.maximum(last - first, 0.0), axis=1).sum())


def _parse_stl(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """(V, 3) float64 vertices and (F, 3) int64 faces of a binary or ASCII STL."""
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    # Binary STL: the triangle count in the header matches the file size exactly.
    if n >= 0 and len(data) == 84 + 50 * n:
        return _binary_records(data, n)
    # ASCII STL is text without NULs; binary records nearly always hold some
    try:
        text: str | None = None if b"\0" in data else data.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is None or not text[:4096].lstrip().lower().startswith("solid"):
        # Not ASCII STL text. Binary STLs may start their free-form header with "solid" and
        # some writers pad the records: take the records the header counts.
        if n >= 0 and len(data) > 84 + 50 * n:
            return _binary_records(data, n)
        why = (
            f"; read as binary, its header counts {n} triangles ({84 + 50 * n} bytes) but "
            f"the file has {len(data)} bytes"
            if n >= 0 and text is None
            else ""
        )
        raise ValueError(
            "not an STL file: expected a binary STL (80-byte header, triangle count, records) "
            f"or an ASCII STL starting with 'solid'{why}"
        )
    try:
        # decoded here: trimesh would guess other encodings with an optional module
        loaded = trimesh.exchange.stl.load_stl_ascii(io.StringIO(text))
    except Exception as exc:  # trimesh raises assorted types on malformed text
        raise ValueError(f"not an STL file: the ASCII STL could not be parsed ({exc})") from exc
    parts = [loaded] if "vertices" in loaded else list(loaded.get("geometry", {}).values())
    if not parts:
        if "endsolid" in text.lower():
            return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        raise ValueError("not an STL file: no 'endsolid' found in the ASCII STL")
    vertices_list, faces_list, base = [], [], 0
    for part in parts:
        v = np.asarray(part["vertices"], dtype=np.float64).reshape(-1, 3)
        f = np.asarray(part["faces"], dtype=np.int64).reshape(-1, 3)
        vertices_list.append(v)
        faces_list.append(f + base)
        base += len(v)
    return np.concatenate(vertices_list), np.concatenate(faces_list)


def _binary_records(data: bytes, n: int) -> tuple[np.ndarray, np.ndarray]:
    rec = np.frombuffer(data, dtype=_STL_RECORD, count=n, offset=84)
    vertices = rec["vertices"].reshape(-1, 3).astype(np.float64)
    return vertices, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)


def _body_count(faces: np.ndarray) -> int:
    """Connected components of the vertices used by faces (one per closed body)."""
    used, inv = np.unique(faces, return_inverse=True)
    f = inv.reshape(-1, 3)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), (len(used),) * 2)
    count, _ = connected_components(graph, directed=False)
    return int(count)


def inside_grid(
    vertices: np.ndarray,
    faces: np.ndarray,
    origin: np.ndarray,
    pitch: float,
    shape: tuple[int, int, int],
) -> np.ndarray:
    """(nx, ny, nz) bool: grid centre origin + (i + 0.5) * pitch lies inside the closed mesh.

    vertices (V, 3) cm, faces (F, 3). One +z ray per grid column; xy snapped to an integer
    lattice so that the covering test is exact, with a top-left fill rule: a column through a
    shared edge or vertex is covered by exactly one triangle on each side, as if it were moved
    by (+eps, +eps^2) in (x, y). Along z a centre counts a crossing when z_centre < z_cross,
    both snapped to the same lattice.
    The result is the half-open rule: a box [a, b) per axis; inside <=> winding number != 0,
    which handles several bodies and inverted normals.
    """
    nx, ny, nz = (int(s) for s in shape)
    origin = np.asarray(origin, dtype=np.float64)
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    rel = vertices - origin
    centres = [(np.arange(n) + 0.5) * pitch for n in (nx, ny, nz)]
    span = max(float(np.abs(rel).max(initial=0.0)), *(float(c[-1]) for c in centres), 1e-300)
    scale = 2.0 ** min(_MAX_SNAP_EXP, math.floor(math.log2(_MAX_SNAPPED / span)))
    vx = _snap(rel[:, 0], scale).astype(np.int64)
    vy = _snap(rel[:, 1], scale).astype(np.int64)
    cx = _snap(centres[0], scale).astype(np.int64)
    cy = _snap(centres[1], scale).astype(np.int64)
    # z is compared on the same lattice (as exact integers in float64), so float noise of a
    # few ulps in a face's z or in the origin cannot move a centre that sits on a face.
    vz = np.ascontiguousarray(rel[:, 2])
    cz = _snap(centres[2], scale)
    diff = np.zeros((nx, ny, nz + 1), dtype=np.int32)
    _accumulate_crossings(vx, vy, vz, faces, cx, cy, cz, scale, diff)
    return _winding_nonzero(diff)


def _snap(x: np.ndarray, scale: float) -> np.ndarray:
    """Nearest lattice point (half up, as the kernel does), float64 holding an integer."""
    return np.floor(np.asarray(x, dtype=np.float64) * scale + 0.5)


@njit(cache=True)
def _top_left(dx, dy):  # pragma: no cover - numba
    """Edge direction (dx, dy) of a CCW triangle whose points with E == 0 are inside.

    Equivalent to moving the sample point by (+eps, +eps^2): E changes by eps * (-dy) +
    eps^2 * dx, so an E == 0 point is inside iff dy < 0, or dy == 0 and dx > 0.
    """
    return dy < 0 or (dy == 0 and dx > 0)


@njit(cache=True)
def _accumulate_crossings(vx, vy, vz, faces, cx, cy, cz, scale, diff):  # pragma: no cover
    """Add each triangle's orientation sign to diff[ix, iy, 0] and subtract it at the count
    of centres below its crossing, so that cumsum over z is the winding number per centre.

    vx, vy : (V,) int64 snapped xy; vz : (V,) float z relative to the origin, cm; cx, cy :
    snapped column centres (ascending); cz : (nz,) snapped centre z (float64 integers);
    scale : lattice points per cm; diff : (nx, ny, nz + 1) int32, accumulated in place.
    """
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        ax = vx[a]
        ay = vy[a]
        bx = vx[b]
        by = vy[b]
        qx = vx[c]
        qy = vy[c]
        area = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
        if area == 0:
            continue  # vertical wall (in the snapped projection): no ray crosses it
        az = vz[a]
        bz = vz[b]
        qz = vz[c]
        sign = 1
        if area < 0:
            # Make the projection CCW so the fill rule sees interior on the left of edges.
            sign = -1
            area = -area
            bx, qx = qx, bx
            by, qy = qy, by
            bz, qz = qz, bz
        # Threshold 0 for top-left edges (E >= 0 inside), 1 otherwise (E > 0 inside).
        t0 = 0 if _top_left(qx - bx, qy - by) else 1
        t1 = 0 if _top_left(ax - qx, ay - qy) else 1
        t2 = 0 if _top_left(bx - ax, by - ay) else 1
        ix0 = np.searchsorted(cx, min(ax, bx, qx), side="left")
        ix1 = np.searchsorted(cx, max(ax, bx, qx), side="right")
        iy0 = np.searchsorted(cy, min(ay, by, qy), side="left")
        iy1 = np.searchsorted(cy, max(ay, by, qy), side="right")
        farea = float(area)
        dzb = bz - az
        dzq = qz - az
        for ix in range(ix0, ix1):
            px = cx[ix]
            for iy in range(iy0, iy1):
                py = cy[iy]
                w0 = (qx - bx) * (py - by) - (qy - by) * (px - bx)
                if w0 < t0:
                    continue
                w1 = (ax - qx) * (py - qy) - (ay - qy) * (px - qx)
                if w1 < t1:
                    continue
                w2 = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
                if w2 < t2:
                    continue
                # Interpolate from vertex a so a horizontal face gives exactly its z.
                z = az + (float(w1) * dzb + float(w2) * dzq) / farea
                m = np.searchsorted(cz, math.floor(z * scale + 0.5), side="left")  # centres below z
                diff[ix, iy, 0] += sign
                diff[ix, iy, m] -= sign


@njit(cache=True)
def _winding_nonzero(diff):  # pragma: no cover - numba
    """(nx, ny, nz) bool from the (nx, ny, nz + 1) difference array: winding != 0."""
    nx, ny, nz1 = diff.shape
    out = np.zeros((nx, ny, nz1 - 1), dtype=np.bool_)
    for ix in range(nx):
        for iy in range(ny):
            w = 0
            for k in range(nz1 - 1):
                w += diff[ix, iy, k]
                out[ix, iy, k] = w != 0
    return out
