"""Distances to the obstacles inside the compiled checks: point-triangle distances, the
capped distance field (exact at its nodes, interpolated and lowered by half a cell diagonal:
a lower bound), the clearance walk of a configuration's centre line, exact distances over
buckets of triangles (docs/METHOD.md, "Task constraints")."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from core.kinematics import (
    along,
    arc_terms,
    frame_state,
    plane_point,
    rotate,
)

MAX_FIELD_NODES = 8_000_000  # float64 nodes of one distance field: 64 MB
MAX_FIELD_TESTS = 150_000_000  # node-triangle distances to build it: a few seconds
MAX_OBSTACLES = 16
MAX_OBSTACLE_FACES = 200_000
DEFAULT_CLEARANCE = 1.0  # cm
FIELD_CELLS_PER_CLEARANCE = 4  # default field cell: clearance / 4
_HALF_DIAGONAL = math.sqrt(3.0) / 2.0


@njit(cache=True, inline="always")
def _seg_sq(px, py, pz, ax, ay, az, bx, by, bz):  # pragma: no cover - numba
    """Squared distance from p to the segment ab."""
    dx, dy, dz = bx - ax, by - ay, bz - az
    ll = dx * dx + dy * dy + dz * dz
    s = 0.0
    if ll > 0.0:
        s = ((px - ax) * dx + (py - ay) * dy + (pz - az) * dz) / ll
        s = min(1.0, max(0.0, s))
    ex, ey, ez = ax + s * dx - px, ay + s * dy - py, az + s * dz - pz
    return ex * ex + ey * ey + ez * ez


@njit(cache=True, inline="always")
def _offset_dots(px, py, pz, vx, vy, vz, abx, aby, abz, acx, acy, acz):  # pragma: no cover
    """q = p - v and its dot products with the edges ab and ac: (q, ab . q, ac . q)."""
    qx, qy, qz = px - vx, py - vy, pz - vz
    return qx, qy, qz, abx * qx + aby * qy + abz * qz, acx * qx + acy * qy + acz * qz


@njit(cache=True)
def point_triangle_sq(px, py, pz, tri):  # pragma: no cover - numba
    """Squared distance from p to the triangle tri (3, 3) (Ericson's Voronoi-region test)."""
    ax, ay, az = tri[0, 0], tri[0, 1], tri[0, 2]
    bx, by, bz = tri[1, 0], tri[1, 1], tri[1, 2]
    cx, cy, cz = tri[2, 0], tri[2, 1], tri[2, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    nx = aby * acz - abz * acy
    ny = abz * acx - abx * acz
    nz = abx * acy - aby * acx
    if nx * nx + ny * ny + nz * nz == 0.0:  # a degenerate triangle is its edges
        return min(
            _seg_sq(px, py, pz, ax, ay, az, bx, by, bz),
            _seg_sq(px, py, pz, bx, by, bz, cx, cy, cz),
            _seg_sq(px, py, pz, cx, cy, cz, ax, ay, az),
        )
    apx, apy, apz, d1, d2 = _offset_dots(px, py, pz, ax, ay, az, abx, aby, abz, acx, acy, acz)
    if d1 <= 0.0 and d2 <= 0.0:
        return apx * apx + apy * apy + apz * apz
    bpx, bpy, bpz, d3, d4 = _offset_dots(px, py, pz, bx, by, bz, abx, aby, abz, acx, acy, acz)
    if d3 >= 0.0 and d4 <= d3:
        return bpx * bpx + bpy * bpy + bpz * bpz
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        return _seg_sq(px, py, pz, ax, ay, az, bx, by, bz)
    cpx, cpy, cpz, d5, d6 = _offset_dots(px, py, pz, cx, cy, cz, abx, aby, abz, acx, acy, acz)
    if d6 >= 0.0 and d5 <= d6:
        return cpx * cpx + cpy * cpy + cpz * cpz
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        return _seg_sq(px, py, pz, ax, ay, az, cx, cy, cz)
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        return _seg_sq(px, py, pz, bx, by, bz, cx, cy, cz)
    # inside the face: distance to the plane
    dn = apx * nx + apy * ny + apz * nz
    return dn * dn / (nx * nx + ny * ny + nz * nz)


def _node_ranges(tri: np.ndarray, origin: np.ndarray, cell: float, band: float, shape):
    """(F, 3) first and (F, 3) one-past-last node index within band of each triangle's box."""
    lo = np.ceil((tri.min(axis=1) - band - origin) / cell)
    hi = np.floor((tri.max(axis=1) + band - origin) / cell) + 1
    n = np.asarray(shape, dtype=float)
    return np.clip(lo, 0, n).astype(np.int64), np.clip(hi, 0, n).astype(np.int64)


@njit(cache=True)
def _field_kernel(tri, first, last, origin, cell, values):  # pragma: no cover - numba
    """values[node] = min(values[node], distance to each triangle) over each triangle's nodes."""
    for f in range(tri.shape[0]):
        t = tri[f]
        for ix in range(first[f, 0], last[f, 0]):
            x = origin[0] + ix * cell
            for iy in range(first[f, 1], last[f, 1]):
                y = origin[1] + iy * cell
                for iz in range(first[f, 2], last[f, 2]):
                    z = origin[2] + iz * cell
                    v = values[ix, iy, iz]
                    d2 = point_triangle_sq(x, y, z, t)
                    if d2 < v * v:
                        values[ix, iy, iz] = math.sqrt(d2)


@dataclass(frozen=True, eq=False)
class DistanceField:
    """Distances to the obstacles' surfaces at the nodes of a grid, for the kernels.

    values : (nx, ny, nz) cm, the exact distance at node origin + index * cell, capped at
    cap (nodes farther than cap from every surface hold cap); every point outside the grid
    lies more than cap from every surface. :meth:`lower_bound` gives what the kernels use.
    """

    values: np.ndarray = field(repr=False)
    origin: np.ndarray
    cell: float
    cap: float

    @property
    def slack(self) -> float:
        """What the interpolated value is lowered by: half a cell diagonal, cm."""
        return self.cell * _HALF_DIAGONAL

    @classmethod
    def build(cls, triangles: np.ndarray, cell: float, cap: float) -> DistanceField:
        """Field of the triangles (F, 3, 3), cm, with node spacing cell, capped at cap."""
        tri = np.ascontiguousarray(triangles, dtype=float)
        pad = cap + cell
        origin = tri.reshape(-1, 3).min(axis=0) - pad
        span = tri.reshape(-1, 3).max(axis=0) + pad - origin
        nodes_f = np.floor(span / cell) + 2
        if not float(np.prod(nodes_f)) <= MAX_FIELD_NODES:
            raise ValueError(
                f"obstacles too large for their clearance: the distance field at {cell:.3g} cm "
                f"needs {float(np.prod(nodes_f)):.3g} nodes, more than the limit of "
                f"{MAX_FIELD_NODES:.3g}; use a larger clearance or smaller obstacles"
            )
        shape = tuple(int(v) for v in nodes_f)
        first, last = _node_ranges(tri, origin, cell, cap, shape)
        tests = float(np.prod(np.maximum(last - first, 0), axis=1).sum())
        if tests > MAX_FIELD_TESTS:
            raise ValueError(
                f"obstacles too detailed for their clearance: the distance field needs "
                f"{tests:.3g} point-triangle tests, more than the limit of "
                f"{MAX_FIELD_TESTS:.3g}; use a larger clearance or fewer triangles"
            )
        values = np.full(shape, float(cap))
        _field_kernel(tri, first, last, origin, float(cell), values)
        values.setflags(write=False)
        origin.setflags(write=False)
        return cls(values, origin, float(cell), float(cap))

    def lower_bound(self, points: np.ndarray) -> np.ndarray:
        """(P,) cm: a lower bound of each point's distance to the surfaces (the kernels' value)."""
        p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        out = np.empty(p.shape[0])
        _lower_bounds(self.values, self.origin, 1.0 / self.cell, self.slack, self.cap, p, out)
        return out


@njit(cache=True)
def field_lower(fv, forg, finv, slack, cap, x, y, z):  # pragma: no cover - numba
    """Lower bound of the distance from (x, y, z) to the obstacles' surfaces, cm.

    Trilinear interpolation of the node distances minus half a cell diagonal; outside the grid, cap
    plus the distance to it; -inf for a non-finite point (it collides).
    """
    fx = (x - forg[0]) * finv
    fy = (y - forg[1]) * finv
    fz = (z - forg[2]) * finv
    if fx != fx or fy != fy or fz != fz:
        return -math.inf
    nx, ny, nz = fv.shape
    if not (0.0 <= fx < nx - 1 and 0.0 <= fy < ny - 1 and 0.0 <= fz < nz - 1):
        # outside the grid, which reaches cap + one cell beyond every surface: the distance
        # to the grid's box plus cap bounds the distance to the surfaces from below
        gx = max(-fx, 0.0, fx - (nx - 1))
        gy = max(-fy, 0.0, fy - (ny - 1))
        gz = max(-fz, 0.0, fz - (nz - 1))
        return cap + math.sqrt(gx * gx + gy * gy + gz * gz) / finv
    ix = int(fx)
    iy = int(fy)
    iz = int(fz)
    ax = fx - ix
    ay = fy - iy
    az = fz - iz
    c00 = fv[ix, iy, iz] * (1.0 - ax) + fv[ix + 1, iy, iz] * ax
    c10 = fv[ix, iy + 1, iz] * (1.0 - ax) + fv[ix + 1, iy + 1, iz] * ax
    c01 = fv[ix, iy, iz + 1] * (1.0 - ax) + fv[ix + 1, iy, iz + 1] * ax
    c11 = fv[ix, iy + 1, iz + 1] * (1.0 - ax) + fv[ix + 1, iy + 1, iz + 1] * ax
    c0 = c00 * (1.0 - ay) + c10 * ay
    c1 = c01 * (1.0 - ay) + c11 * ay
    return c0 * (1.0 - az) + c1 * az - slack


@njit(cache=True)
def _lower_bounds(fv, forg, finv, slack, cap, points, out):  # pragma: no cover - numba
    for p in range(points.shape[0]):
        out[p] = field_lower(fv, forg, finv, slack, cap, points[p, 0], points[p, 1], points[p, 2])


@njit(cache=True)
def config_clear(lengths, k, c, s, frame0, geo, clearance, spacing):  # pragma: no cover
    """Whether one configuration's sampled centre line keeps the clearance.

    k, c, s : (m,) kappa, cos theta, sin theta; geo : Obstacles.geometry(exact), the field
    bound or the exact distances. Walks the points of :func:`centerline_points` in order and
    skips those an earlier point's distance covers (both are 1-Lipschitz lower bounds).
    """
    m = lengths.shape[0]
    rx, ry, rz, tx, ty, tz, ux, uy, uz, wx, wy, wz = frame_state(frame0)
    d = clearance_at(geo, rx, ry, rz)
    if d < clearance:
        return False
    free = d - clearance  # arc length ahead that this bound proves clear
    for i in range(m):
        lb, ls, lt = lengths[i, 0], lengths[i, 1], lengths[i, 2]
        kk = k[i]
        nx, ny, nz, bx, by, bz = rotate(c[i], s[i], ux, uy, uz, wx, wy, wz)
        ax, ay, az = along(rx, ry, rz, lb, tx, ty, tz)
        co, si, sk, ck = arc_terms(kk, ls)
        ex, ey, ez = plane_point(ax, ay, az, sk, tx, ty, tz, ck, nx, ny, nz)
        t2x, t2y, t2z, ux, uy, uz = rotate(co, si, tx, ty, tz, nx, ny, nz)
        # the joint's pieces: the base from r along t, the spine's arc from a in the plane
        # (t, n), the top from e along t2
        for piece in range(3):
            if piece == 0:
                length, px, py, pz, vx, vy, vz = lb, rx, ry, rz, tx, ty, tz
            elif piece == 1:
                length, px, py, pz, vx, vy, vz = ls, ax, ay, az, tx, ty, tz
            else:
                length, px, py, pz, vx, vy, vz = lt, ex, ey, ez, t2x, t2y, t2z
            if length > 0.0:
                n = math.ceil(length / spacing)
                step = length / n
                for j in range(1, n + 1):
                    free -= step
                    if free < 0.0:
                        sg = length * j / n
                        if piece == 1:
                            _, _, ska, cka = arc_terms(kk, sg)
                            x, y, z = plane_point(px, py, pz, ska, vx, vy, vz, cka, nx, ny, nz)
                        else:
                            x, y, z = along(px, py, pz, sg, vx, vy, vz)
                        d = clearance_at(geo, x, y, z)
                        if d < clearance:
                            return False
                        free = d - clearance
        rx, ry, rz = along(ex, ey, ez, lt, t2x, t2y, t2z)
        tx, ty, tz = t2x, t2y, t2z
        wx, wy, wz = bx, by, bz
    return True


@njit(cache=True)
def configs_clear(lengths, kappa, theta, frame0, geo, clearance, spacing, out):  # pragma: no cover
    m = lengths.shape[0]
    c = np.empty(m)
    s = np.empty(m)
    for q in range(kappa.shape[0]):
        for i in range(m):
            c[i] = math.cos(theta[q, i])
            s[i] = math.sin(theta[q, i])
        out[q] = config_clear(lengths, kappa[q], c, s, frame0, geo, clearance, spacing)


@njit(cache=True)
def exact_distance(tri, bstart, bidx, borg, binv, cap, x, y, z):  # pragma: no cover - numba
    """Distance from (x, y, z) to the nearest triangle, capped at cap (exact below it).

    The triangles (F, 3, 3) are bucketed on a grid (origin borg, 1 / cell binv) whose cells
    list, in bidx[bstart[c]:bstart[c + 1]], every triangle whose box grown by cap meets them;
    a point off the grid lies farther than cap plus its distance to the grid from them all.
    """
    if x != x or y != y or z != z:
        return -math.inf
    nx, ny, nz = bstart.shape[0], bstart.shape[1], bstart.shape[2] - 1
    fx = (x - borg[0]) * binv
    fy = (y - borg[1]) * binv
    fz = (z - borg[2]) * binv
    if not (0.0 <= fx < nx and 0.0 <= fy < ny and 0.0 <= fz < nz):
        gx = max(-fx, 0.0, fx - nx)
        gy = max(-fy, 0.0, fy - ny)
        gz = max(-fz, 0.0, fz - nz)
        return cap + math.sqrt(gx * gx + gy * gy + gz * gz) / binv
    ix, iy, iz = int(fx), int(fy), int(fz)
    best = cap * cap
    for j in range(bstart[ix, iy, iz], bstart[ix, iy, iz + 1]):
        d2 = point_triangle_sq(x, y, z, tri[bidx[j]])
        if d2 < best:
            best = d2
    return math.sqrt(best)


@njit(cache=True)
def clearance_at(geo, x, y, z):  # pragma: no cover - numba
    """A lower bound of the distance from (x, y, z) to the obstacles: the field's (geo[0]
    False) or the exact one (geo[0] True); see Obstacles.geometry."""
    exact, fv, forg, finv, slack, fcap, tri, bstart, bidx, borg, binv, bcap = geo
    if exact:
        return exact_distance(tri, bstart, bidx, borg, binv, bcap, x, y, z)
    return field_lower(fv, forg, finv, slack, fcap, x, y, z)


@njit(cache=True)
def _fill_buckets(first, last, bstart, bidx):  # pragma: no cover - numba
    """CSR lists of the triangles meeting each bucket; bstart holds running counts on entry."""
    fill = bstart.copy()
    for f in range(first.shape[0]):
        for ix in range(first[f, 0], last[f, 0]):
            for iy in range(first[f, 1], last[f, 1]):
                for iz in range(first[f, 2], last[f, 2]):
                    bidx[fill[ix, iy, iz]] = f
                    fill[ix, iy, iz] += 1


@njit(cache=True)
def _count_buckets(first, last, counts):  # pragma: no cover - numba
    for f in range(first.shape[0]):
        for ix in range(first[f, 0], last[f, 0]):
            for iy in range(first[f, 1], last[f, 1]):
                for iz in range(first[f, 2], last[f, 2]):
                    counts[ix, iy, iz] += 1


MAX_BUCKETS = 1_000_000
MAX_BUCKET_ENTRIES = 20_000_000


def buckets(tri: np.ndarray, cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(bstart (nx, ny, nz + 1) int64, bidx int64, origin (3,), cell) of :func:`exact_distance`.

    bstart[ix, iy, iz] .. bstart[ix, iy, iz + 1] is cell (ix, iy, iz)'s range in bidx (the
    cells of one column are consecutive, and each column continues the previous one)."""
    lo = tri.reshape(-1, 3).min(axis=0) - cap
    span = tri.reshape(-1, 3).max(axis=0) + cap - lo
    cell = max(2.0 * cap, float(np.prod(span) / MAX_BUCKETS) ** (1.0 / 3.0))
    shape = np.maximum(np.ceil(span / cell), 1).astype(np.int64)
    first = np.clip(np.floor((tri.min(axis=1) - cap - lo) / cell), 0, shape - 1).astype(np.int64)
    last = np.clip(np.floor((tri.max(axis=1) + cap - lo) / cell) + 1, 1, shape).astype(np.int64)
    entries = int(np.prod(last - first, axis=1).sum())
    if entries > MAX_BUCKET_ENTRIES:
        raise ValueError(
            f"obstacles too detailed: {len(tri)} triangles fill {entries} grid cells, more "
            f"than the limit of {MAX_BUCKET_ENTRIES}; simplify them"
        )
    counts = np.zeros(tuple(int(v) for v in shape), dtype=np.int64)
    _count_buckets(first, last, counts)
    flat = np.concatenate([[0], np.cumsum(counts.ravel())])
    nx, ny, nz = counts.shape
    # per column (ix, iy): nz + 1 running offsets, the last equal to the next column's first
    cols = flat[:-1].reshape(nx, ny, nz)
    bstart = np.concatenate([cols, (cols[..., -1] + counts[..., -1])[..., None]], axis=2)
    bidx = np.empty(entries, dtype=np.int64)
    _fill_buckets(first, last, np.ascontiguousarray(bstart[..., :nz]), bidx)
    return np.ascontiguousarray(bstart), bidx, lo, cell
