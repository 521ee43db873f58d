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

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numba import njit

from core.kinematics import (
    along,
    arc_terms,
    check_lengths,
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


# ----------------------------------------------------------------------------- tip tangents


def _piece_count(length: np.ndarray | float, spacing: float):
    """Arcs a piece of this length is cut into: ceil(length / spacing), 0 for no piece."""
    return np.where(np.asarray(length) > 0.0, np.ceil(np.asarray(length) / spacing), 0.0)


def centerline_points(
    lengths, kappa, theta, frame0: np.ndarray, spacing: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain-numpy walk of the chain: (points, tips, tangents) of N configurations.

    lengths : (m, 3) cm; kappa, theta : (N, m) (signed kappa allowed); frame0 : (4, 3)
    spacing : cm; None: no centre-line points (points is then (N, 0, 3))
    returns points (N, P, 3) cm, the robot's base point first and then every piece's points
    (see the module docstring); tips (N, 3) cm; tangents (N, 3) unit tip tangents.
    """
    lengths = check_lengths(lengths)
    kappa = np.atleast_2d(np.asarray(kappa, dtype=float))
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    n, m = kappa.shape
    if m != lengths.shape[0] or theta.shape != kappa.shape:
        raise ValueError(
            f"kappa and theta must have shape (N, {lengths.shape[0]}), got {kappa.shape} "
            f"and {theta.shape}"
        )
    r = np.broadcast_to(frame0[0], (n, 3)).copy()
    t = np.broadcast_to(frame0[1], (n, 3)).copy()
    u = np.broadcast_to(frame0[2], (n, 3)).copy()
    w = np.broadcast_to(frame0[3], (n, 3)).copy()
    pts: list[np.ndarray] = [r[:, None, :].copy()] if spacing is not None else []

    def arc(k: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # sin(k s)/k and (1 - cos(k s))/k with the straight limit, as kinematics.arc_terms
        phi = k * s
        small = np.abs(phi) < 1e-3
        safe = np.where(small, 1.0, k)
        p2 = phi * phi
        sk = np.where(small, s * (1 - p2 / 6 * (1 - p2 / 20)), np.sin(phi) / safe)
        ck = np.where(
            small, s * phi * (0.5 - p2 / 24 * (1 - p2 / 30)), 2 * np.sin(phi / 2) ** 2 / safe
        )
        return sk, ck

    for i in range(m):
        lb, ls, lt = lengths[i]
        ct = np.cos(theta[:, i])[:, None]
        st = np.sin(theta[:, i])[:, None]
        k = kappa[:, i][:, None]
        nrm = ct * u + st * w
        b = ct * w - st * u
        a = r + lb * t
        sk, ck = arc(k, np.full((n, 1), ls))
        e = a + sk * t + ck * nrm
        phi = k * ls
        t2 = np.cos(phi) * t + np.sin(phi) * nrm
        if spacing is not None:
            nb, ns, nt = (int(v) for v in _piece_count(np.array([lb, ls, lt]), spacing))
            if nb:
                sig = lb * np.arange(1, nb + 1) / nb
                pts.append(r[:, None, :] + sig[None, :, None] * t[:, None, :])
            if ns:
                sig = ls * np.arange(1, ns + 1) / ns
                ska, cka = arc(k, np.broadcast_to(sig, (n, ns)))
                pts.append(
                    a[:, None, :]
                    + ska[..., None] * t[:, None, :]
                    + cka[..., None] * nrm[:, None, :]
                )
            if nt:
                sig = lt * np.arange(1, nt + 1) / nt
                pts.append(e[:, None, :] + sig[None, :, None] * t2[:, None, :])
        r = e + lt * t2
        u = np.cos(phi) * nrm - np.sin(phi) * t
        w = b
        t = t2
    points = np.concatenate(pts, axis=1) if pts else np.zeros((n, 0, 3))
    return points, r, t


def tip_tangents(lengths, kappa, theta, frame0: np.ndarray) -> np.ndarray:
    """(N, 3) unit tip tangents of N configurations (the plain-numpy reference walk)."""
    return centerline_points(lengths, kappa, theta, frame0)[2]


# ----------------------------------------------------------------------------- approach


@dataclass(frozen=True, eq=False)
class Approach:
    """Approach directions of a workspace's targets.

    directions : (K, 3) unit vectors aligned with the workspace's targets (the tool's
    direction of travel into each target); max_angle : degrees in (0, 180].
    """

    directions: np.ndarray = field(repr=False)
    max_angle: float

    def __post_init__(self) -> None:
        d = np.array(self.directions, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] < 1:
            raise ValueError(f"approach directions must have shape (K, 3), got {d.shape}")
        norm = np.linalg.norm(d, axis=1)
        if not (np.all(np.isfinite(d)) and np.all(norm >= 1e-9)):
            raise ValueError("approach directions must be finite non-zero vectors")
        d = np.ascontiguousarray(d / norm[:, None])
        d.setflags(write=False)
        object.__setattr__(self, "directions", d)
        if not (0.0 < float(self.max_angle) <= 180.0):
            raise ValueError(f"max_angle must lie in (0, 180] degrees, got {self.max_angle}")
        object.__setattr__(self, "max_angle", float(self.max_angle))

    @classmethod
    def uniform(cls, direction, max_angle: float, n_targets: int) -> Approach:
        """The same direction (3,) for all n_targets targets."""
        d = np.asarray(direction, dtype=float).reshape(3)
        return cls(np.tile(d, (n_targets, 1)), max_angle)

    @property
    def n_targets(self) -> int:
        return int(self.directions.shape[0])

    @property
    def cos_max(self) -> float:
        """cos(max_angle): a tangent t passes when t . d >= cos_max."""
        return math.cos(math.radians(self.max_angle))

    def angles(self, tangents: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(P,) degrees between unit tangents (P, 3) and the directions of targets (P,)."""
        c = np.einsum("ij,ij->i", np.asarray(tangents, dtype=float), self.directions[targets])
        return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))

    def ok(self, tangents: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """(P,) bool: each unit tangent lies within max_angle of its target's direction."""
        tangents = np.asarray(tangents, dtype=float)
        c = np.einsum("ij,ij->i", tangents, self.directions[targets])
        return (c >= self.cos_max) & np.all(np.isfinite(tangents), axis=1)

    def to_dict(self) -> dict:
        return {"max_angle": self.max_angle, "n_targets": self.n_targets}


# ----------------------------------------------------------------------------- distances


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
def _configs_clear(lengths, kappa, theta, frame0, geo, clearance, spacing, out):  # pragma: no cover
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


# ----------------------------------------------------------------------------- obstacles


@dataclass(frozen=True, eq=False)
class Obstacle:
    """One obstacle: a watertight mesh in the robot frame, cm."""

    mesh: trimesh.Trimesh = field(repr=False)
    label: str = "obstacle"

    def __post_init__(self) -> None:
        mesh = self.mesh
        if len(mesh.faces) == 0:
            raise ValueError(f"obstacle {self.label!r} is empty: it has no triangles")
        if len(mesh.faces) > MAX_OBSTACLE_FACES:
            raise ValueError(
                f"obstacle {self.label!r} has {len(mesh.faces)} triangles, more than the "
                f"limit of {MAX_OBSTACLE_FACES}; simplify it"
            )
        if not np.all(np.isfinite(mesh.vertices)):
            raise ValueError(f"obstacle {self.label!r} has non-finite vertex coordinates")
        if not mesh.is_watertight:
            raise ValueError(
                f"obstacle {self.label!r} is not watertight: every edge must be shared by "
                "exactly two triangles (inside and outside must be defined)"
            )

    @property
    def triangles(self) -> np.ndarray:
        return np.asarray(self.mesh.triangles, dtype=float)

    def contains(self, point) -> bool:
        """Whether the point (3,) lies inside (the voxeliser's exact inside test)."""
        from core.workspace import inside_grid

        p = np.asarray(point, dtype=float).reshape(3)
        v = np.asarray(self.mesh.vertices, dtype=float)
        f = np.asarray(self.mesh.faces, dtype=np.int64)
        return bool(inside_grid(v, f, p - 0.5, 1.0, (1, 1, 1))[0, 0, 0])


@njit(cache=True)
def _distances(tri, bstart, bidx, borg, binv, cap, points, out):  # pragma: no cover - numba
    for p in range(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        out[p] = exact_distance(tri, bstart, bidx, borg, binv, cap, x, y, z)


@dataclass(frozen=True, eq=False)
class Obstacles:
    """The obstacles of a problem and the clearance every centre-line point must keep.

    clearance : cm (body radius plus margin); spacing = clearance / 2 between sampled
    centre-line points; distance_field : the kernels' field (cell clearance / 4 by default);
    the triangles bucketed for exact distances (:func:`exact_distance`).
    """

    items: tuple[Obstacle, ...]
    clearance: float
    distance_field: DistanceField = field(repr=False)
    _triangles: np.ndarray = field(repr=False)
    _buckets: tuple = field(repr=False)

    @classmethod
    def build(
        cls,
        items: list[Obstacle] | tuple[Obstacle, ...],
        clearance: float,
        cell: float | None = None,
    ) -> Obstacles:
        items = tuple(items)
        if not 1 <= len(items) <= MAX_OBSTACLES:
            raise ValueError(f"give 1 to {MAX_OBSTACLES} obstacles, got {len(items)}")
        if not (math.isfinite(clearance) and clearance > 0.0):
            raise ValueError(f"clearance must be a positive length (cm), got {clearance}")
        h = clearance / FIELD_CELLS_PER_CLEARANCE if cell is None else float(cell)
        tri = np.ascontiguousarray(np.concatenate([o.triangles for o in items]))
        tri.setflags(write=False)
        # nodes farther than the clearance plus two cells from every surface are all alike:
        # their bound stays above the clearance, so the field can stop there
        fld = DistanceField.build(tri, h, clearance + 2.0 * h)
        return cls(items, float(clearance), fld, tri, buckets(tri, clearance + 1.0))

    @property
    def spacing(self) -> float:
        """Largest arc length between two sampled centre-line points, cm."""
        return 0.5 * self.clearance

    def geometry(self, exact: bool) -> tuple:
        """What :func:`clearance_at` reads: the field bound (exact False) or exact distances."""
        f = self.distance_field
        bstart, bidx, borg, bcell = self._buckets
        return (
            exact, f.values, f.origin, 1.0 / f.cell, f.slack, f.cap,
            self._triangles, bstart, bidx, borg, 1.0 / bcell, self.clearance + 1.0,
        )  # fmt: skip

    def distances(self, points: np.ndarray) -> np.ndarray:
        """(P,) exact distances of points (P, 3) to the nearest obstacle surface, cm, capped
        at clearance plus one cm (off the triangles' grid: at least that)."""
        p = np.ascontiguousarray(np.asarray(points, dtype=float).reshape(-1, 3))
        out = np.empty(p.shape[0])
        bstart, bidx, borg, bcell = self._buckets
        _distances(self._triangles, bstart, bidx, borg, 1.0 / bcell, self.clearance + 1.0, p, out)
        return out

    def _clear(self, lengths, kappa, theta, frame0: np.ndarray, exact: bool) -> np.ndarray:
        kappa = np.ascontiguousarray(np.atleast_2d(kappa), dtype=float)
        theta = np.ascontiguousarray(np.atleast_2d(theta), dtype=float)
        out = np.zeros(kappa.shape[0], dtype=np.bool_)
        _configs_clear(
            check_lengths(lengths), kappa, theta, frame0, self.geometry(exact), self.clearance,
            self.spacing, out,
        )  # fmt: skip
        return out

    def clear(self, lengths, kappa, theta, frame0: np.ndarray) -> np.ndarray:
        """(N,) bool: the exact replay of N configurations (kappa, theta (N, m)): every
        sampled centre-line point keeps the clearance by the exact mesh distances."""
        return self._clear(lengths, kappa, theta, frame0, True)

    def clear_fast(self, lengths, kappa, theta, frame0: np.ndarray) -> np.ndarray:
        """(N,) bool: the kernels' conservative check (the distance field's bound)."""
        return self._clear(lengths, kappa, theta, frame0, False)

    def check_base(self, base_position) -> None:
        """ValueError unless the base lies outside every obstacle by at least the clearance."""
        base = np.asarray(base_position, dtype=float).reshape(3)
        where = ", ".join(f"{v:g}" for v in base)
        for i, o in enumerate(self.items):
            if o.contains(base):
                raise ValueError(
                    f"the robot's base ({where}) lies inside obstacle {i} ({o.label}): move "
                    "the base or the obstacle"
                )
        d = float(self.distances(base[None])[0])
        if d < self.clearance:
            raise ValueError(
                f"the robot's base ({where}) lies {d:.3g} cm from an obstacle, less than the "
                f"clearance of {self.clearance:g} cm: no configuration can keep clear"
            )

    def to_dict(self) -> dict:
        return {
            "clearance": self.clearance,
            "field_cell": self.distance_field.cell,
            "obstacles": [
                {
                    "label": o.label,
                    "faces": len(o.mesh.faces),
                    "bounds": np.asarray(o.mesh.bounds, dtype=float).tolist(),
                }
                for o in self.items
            ],
        }


def no_geometry() -> tuple:
    """A geometry tuple for kernels called without obstacles (never read)."""
    z3 = np.zeros((1, 1, 1))
    return (
        False, z3, np.zeros(3), 1.0, 0.0, math.inf, np.zeros((1, 3, 3)),
        np.zeros((1, 1, 2), dtype=np.int64), np.zeros(1, dtype=np.int64), np.zeros(3), 1.0,
        math.inf,
    )  # fmt: skip


# ----------------------------------------------------------------------------- together


@dataclass(frozen=True, eq=False)
class TaskConstraints:
    """What a problem asks beyond the tip reaching each target (either part may be absent)."""

    approach: Approach | None = None
    obstacles: Obstacles | None = None

    @property
    def active(self) -> bool:
        return self.approach is not None or self.obstacles is not None

    def check(self, n_targets: int, base_position) -> None:
        """ValueError unless these constraints fit a workspace of n_targets and the base."""
        if self.approach is not None and self.approach.n_targets != n_targets:
            raise ValueError(
                f"the approach gives {self.approach.n_targets} directions for {n_targets} targets"
            )
        if self.obstacles is not None:
            self.obstacles.check_base(base_position)

    def replay(
        self, lengths, kappa, theta, frame0: np.ndarray, targets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ok, tangents) of certificates (N, m) for targets (N,): the exact approach and
        clearance checks (the tip criterion is the caller's)."""
        targets = np.asarray(targets, dtype=np.int64)
        tangents = tip_tangents(lengths, kappa, theta, frame0) if targets.size else np.zeros((0, 3))
        ok = np.ones(targets.size, dtype=bool)
        if self.approach is not None and targets.size:
            ok &= self.approach.ok(tangents, targets)
        if self.obstacles is not None and ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.obstacles.clear(lengths, kappa[idx], theta[idx], frame0)
        return ok, tangents

    def to_dict(self) -> dict:
        out: dict = {}
        if self.approach is not None:
            out["approach"] = self.approach.to_dict()
        if self.obstacles is not None:
            out.update(self.obstacles.to_dict())
        return out
