"""Closed meshes: the checks a solid must pass (watertight, oriented, a volume; its bodies) and
voxelisation's inside test, which grid-cell centres lie inside, by exact integer winding
numbers along grid columns (compiled kernels)."""

from __future__ import annotations

import math

import numpy as np
import trimesh
from numba import njit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .limits import MAX_SNAP_EXP, MAX_SNAPPED, check_coords
from .placement import units_hint
from .units import DEFAULT_UNITS


def closed_volume(
    vertices: np.ndarray,
    faces: np.ndarray,
    topology: trimesh.Trimesh,
    fmt: str | None = None,
    units: str | None = None,
) -> float:
    """The volume, cm^3, of a closed mesh (vertices (V, 3) cm, faces (F, 3)), after the
    checks every solid must pass; topology : a trimesh with the same faces (watertightness
    and orientation do not depend on the vertex positions). units : the unit its file was
    read in (None: cm), for a hint when the part lies too far out."""
    if len(faces) == 0:
        raise ValueError("mesh is empty: it has no triangles")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh has non-finite vertex coordinates (NaN or inf)")
    used = np.unique(faces)
    try:
        check_coords(vertices[used], "mesh vertex")
    except ValueError as exc:
        size = vertices[used].max(axis=0) - vertices[used].min(axis=0)
        raise ValueError(f"{exc}{units_hint(size, units or DEFAULT_UNITS, fmt)}") from None
    solid = " (a STEP part must be a closed solid, not a surface)" if fmt == "step" else ""
    if not topology.is_watertight:
        raise ValueError(
            "mesh is not watertight: every edge must be shared by exactly two triangles "
            f"(close holes and merge duplicate vertices before uploading){solid}"
        )
    if not topology.is_winding_consistent:
        raise ValueError(
            "mesh faces are not consistently oriented: some triangles are flipped relative "
            "to their neighbours (fix the normals before uploading)"
        )
    lo = vertices[used].min(axis=0)
    extent = vertices[used].max(axis=0) - lo
    # Divergence theorem about lo (a closed mesh's volume does not depend on the point; lo
    # keeps the products small). Computed here because trimesh warns on flat meshes.
    tri = vertices[faces] - lo
    volume = abs(float(np.einsum("ij,ij->", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])))) / 6.0
    # Relative test: a flat or collapsed mesh has a volume at rounding level of its size.
    if not volume > 1e-9 * float(extent.max()) ** 3 or float(extent.min()) <= 0.0:
        raise ValueError(f"mesh has zero volume: it is flat or degenerate{solid}")
    return volume


def body_count(faces: np.ndarray) -> int:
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
    if min(nx, ny, nz) < 1:
        raise ValueError(f"inside_grid: the grid shape must be positive, got {tuple(shape)}")
    origin = np.asarray(origin, dtype=np.float64)
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(
            f"inside_grid: vertices must be (V, 3) and faces (F, 3), got {vertices.shape} "
            f"and {faces.shape}"
        )
    if faces.size and (faces.min() < 0 or faces.max() >= vertices.shape[0]):
        raise ValueError(f"inside_grid: face indices must lie in [0, {vertices.shape[0]})")
    rel = vertices - origin
    centres = [(np.arange(n) + 0.5) * pitch for n in (nx, ny, nz)]
    span = max(float(np.abs(rel).max(initial=0.0)), *(float(c[-1]) for c in centres), 1e-300)
    scale = 2.0 ** min(MAX_SNAP_EXP, math.floor(math.log2(MAX_SNAPPED / span)))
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
    n_v = vx.shape[0]
    if vy.shape[0] != n_v or vz.shape[0] != n_v or faces.shape[1] != 3:
        raise ValueError("_accumulate_crossings: array shapes do not match")
    if diff.shape[0] != cx.shape[0] or diff.shape[1] != cy.shape[0]:
        raise ValueError("_accumulate_crossings: diff does not match the centres")
    if diff.shape[2] != cz.shape[0] + 1:
        raise ValueError("_accumulate_crossings: diff does not match the centres")
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        if not (0 <= a < n_v and 0 <= b < n_v and 0 <= c < n_v):
            continue  # the wrapper refuses such faces; the kernel never reads past the end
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
