"""An independent reference for the no-false-positive guarantee: plain numpy and trimesh only.

Nothing here imports core. The forward kinematics is the paper's recursion as docs/METHOD.md
writes it ("The robot and its forward kinematics"), spelled out again; the target test is the
cube around the target's centre (half a pitch each way) or the ball of radius epsilon; the
cone test is an angle in degrees (not a cosine); the clearance is trimesh's exact point-to-
triangle distance and a winding-number inside test. Tests hold every certificate the product
reports to this, so a product check that is broken or skipped cannot be hidden by the same
check being used to verify it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

# a test-side slack far below anything a lying certificate would need (cm, rad, 1/cm)
TOL = 1e-7


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def base_pose(position, tangent, normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(r_b, t_b, n_b) with n_b made orthogonal to t_b (Gram-Schmidt)."""
    t = unit(tangent)
    n = np.asarray(normal, dtype=float)
    n = unit(n - np.dot(n, t) * t)
    return np.asarray(position, dtype=float), t, n


def design_lengths(fixed, free, x) -> np.ndarray:
    """(m, 3) [base, spine, top] lengths: the fixed ones with design x written into ``free``."""
    out = np.array(fixed, dtype=float)
    for (j, p), v in zip(free, np.asarray(x, dtype=float).reshape(-1), strict=True):
        out[j, p] = v
    return out


def _arc(kappa: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin(kappa s) / kappa and (1 - cos(kappa s)) / kappa without a division (np.sinc)."""
    phi = kappa * s
    return s * np.sinc(phi / np.pi), s * np.sin(phi / 2) * np.sinc(phi / (2 * np.pi))


def forward(lengths, kappa, theta, pose, spacing: float | None = None):
    """The chain of N configurations: (tips (N, 3), tangents (N, 3), points (N, P, 3)).

    lengths : (m, 3) cm; kappa, theta : (N, m); pose : (r_b, t_b, n_b). points (spacing given)
    are the centre line's sampled points as docs/METHOD.md defines them: the base point, then
    per piece of length L the ends of ceil(L / spacing) equal arcs.
    """
    lengths = np.asarray(lengths, dtype=float)
    kappa = np.atleast_2d(np.asarray(kappa, dtype=float))
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    n = kappa.shape[0]
    r = np.tile(pose[0], (n, 1))
    t = np.tile(pose[1], (n, 1))
    nt = np.tile(pose[2], (n, 1))  # n~_i, the normal carried from the previous joint
    pts = [r[:, None, :]]
    for i, (lb, ls, lt) in enumerate(lengths):
        c, s = np.cos(theta[:, i])[:, None], np.sin(theta[:, i])[:, None]
        nrm = nt * c + np.cross(t, nt) * s
        k = kappa[:, i][:, None]
        phi = k * ls
        sk, ck = _arc(k, ls)
        t2 = t * np.cos(phi) + nrm * np.sin(phi)
        if spacing is not None:
            for length, kind in ((lb, "base"), (ls, "spine"), (lt, "top")):
                if length <= 0:
                    continue
                sig = length * np.arange(1, int(np.ceil(length / spacing)) + 1)
                sig = sig / np.ceil(length / spacing)
                if kind == "base":
                    pts.append(r[:, None] + sig[None, :, None] * t[:, None])
                elif kind == "spine":
                    a, b = _arc(k, sig[None, :])
                    pts.append(r[:, None] + lb * t[:, None] + a[..., None] * t[:, None]
                               + b[..., None] * nrm[:, None])  # fmt: skip
                else:
                    end = r + (lb + sk) * t + ck * nrm
                    pts.append(end[:, None] + sig[None, :, None] * t2[:, None])
        r = r + (lb + sk + lt * np.cos(phi)) * t + (ck + lt * np.sin(phi)) * nrm
        nt = nrm * np.cos(phi) - t * np.sin(phi)
        t = t2
    return r, t, np.concatenate(pts, axis=1)


def winding_numbers(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(P,) generalised winding numbers (van Oosterom and Strackee's solid angles / 4 pi):
    about 1 inside a closed outward-oriented mesh, about 0 outside."""
    tri = np.asarray(mesh.triangles, dtype=float)
    out = np.empty(len(points))
    for lo in range(0, len(points), 2048):
        p = points[lo : lo + 2048]
        a, b, c = (tri[None, :, j, :] - p[:, None, :] for j in range(3))
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        det = np.einsum("...i,...i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("...i,...i", a, b) * lc
               + np.einsum("...i,...i", b, c) * la + np.einsum("...i,...i", c, a) * lb)  # fmt: skip
        out[lo : lo + 2048] = np.arctan2(det, den).sum(axis=1) / (2 * np.pi)
    return out


def surface_distances(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(P,) exact distance of each point to the mesh's surface: trimesh's closest point on
    every triangle (trimesh.triangles.closest_point), the least over the triangles."""
    tri = np.asarray(mesh.triangles, dtype=float)
    f = len(tri)
    out = np.empty(len(points))
    step = max(1, 400_000 // f)
    for lo in range(0, len(points), step):
        p = points[lo : lo + step]
        q = trimesh.triangles.closest_point(np.tile(tri, (len(p), 1, 1)), np.repeat(p, f, axis=0))
        d = np.linalg.norm(q - np.repeat(p, f, axis=0), axis=1).reshape(len(p), f)
        out[lo : lo + step] = d.min(axis=1)
    return out


@dataclass
class Reference:
    """What a certificate must satisfy, restated from the problem's data (not its code).

    centres : (K, 3) target centres, cm; pitch : cube edge (None for a point list);
    eps : cm; r_min : (m,) cm; directions : (K, 3) and max_angle (degrees) or None;
    obstacles : watertight meshes in the robot frame, with clearance (cm).
    """

    lengths: np.ndarray
    pose: tuple[np.ndarray, np.ndarray, np.ndarray]
    r_min: np.ndarray
    centres: np.ndarray
    pitch: float | None
    eps: float
    directions: np.ndarray | None = None
    max_angle: float | None = None
    obstacles: tuple[trimesh.Trimesh, ...] = ()
    clearance: float = 0.0

    def check(self, kappa, theta, targets) -> dict[str, np.ndarray]:
        """Each test of N certificates (kappa, theta (N, m)) for targets (N,): name -> (N,)
        bool. A certificate is sound when all of them hold (see :meth:`ok`)."""
        kappa = np.atleast_2d(np.asarray(kappa, dtype=float))
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        targets = np.asarray(targets, dtype=np.int64)
        kmax = 1.0 / np.asarray(self.r_min, dtype=float)
        finite = np.all(np.isfinite(kappa), axis=1) & np.all(np.isfinite(theta), axis=1)
        k = np.where(np.isfinite(kappa), kappa, 0.0)
        th = np.where(np.isfinite(theta), theta, 0.0)
        spacing = self.clearance / 2 if self.obstacles else None
        tips, tangents, pts = forward(self.lengths, k, th, self.pose, spacing)
        off = tips - self.centres[targets]
        dist = np.linalg.norm(off, axis=1)
        in_cube = (
            np.all(np.abs(off) <= self.pitch / 2 + TOL, axis=1)
            if self.pitch is not None
            else np.zeros(len(targets), dtype=bool)
        )
        out = {
            "finite": finite,
            "curvature": np.all((k >= -TOL) & (k <= kmax * (1 + TOL)), axis=1),
            "target": in_cube | (dist <= self.eps + TOL),
        }
        if self.directions is not None:
            d = unit(self.directions[targets])
            cos = np.einsum("ij,ij->i", tangents, d)
            sin = np.linalg.norm(np.cross(tangents, d), axis=1)
            out["cone"] = np.degrees(np.arctan2(sin, cos)) <= self.max_angle + 1e-6
        if self.obstacles:
            flat = pts.reshape(-1, 3)
            clear = np.ones(len(targets), dtype=bool)
            for mesh in self.obstacles:
                # a point farther than the clearance from the mesh's box is farther from the
                # mesh too: only the others need the exact distances
                lo, hi = np.asarray(mesh.bounds, dtype=float)
                box = np.linalg.norm(np.maximum(np.maximum(lo - flat, flat - hi), 0.0), axis=1)
                near = np.flatnonzero(box < self.clearance)
                good = np.ones(len(flat), dtype=bool)
                if near.size:
                    d = surface_distances(mesh, flat[near])
                    w = winding_numbers(mesh, flat[near])
                    good[near] = (d >= self.clearance - TOL) & (np.abs(w) < 0.5)
                clear &= good.reshape(pts.shape[:2]).all(axis=1)
            out["clearance"] = clear
        return out

    def ok(self, kappa, theta, targets) -> np.ndarray:
        """(N,) bool: every test of :meth:`check` holds."""
        checks = self.check(kappa, theta, targets)
        return np.logical_and.reduce(list(checks.values()))

    def failures(self, kappa, theta, targets) -> dict[str, list[int]]:
        """The targets each failed test rejects (empty when every certificate is sound)."""
        targets = np.asarray(targets, dtype=np.int64)
        return {
            name: targets[~good].tolist()
            for name, good in self.check(kappa, theta, targets).items()
            if not good.all()
        }


def of_problem(problem, x) -> Reference:
    """The reference for design x of a core Problem, read from its data: the robot's fixed
    and free lengths, base pose and r_min, the workspace's target centres and pitch, the
    problem's epsilon, the approach's directions and angle, the obstacles' placed meshes."""
    rb = problem.robot
    ws = problem.workspace
    tc = problem.constraints
    ap = None if tc is None else tc.approach
    obs = None if tc is None else tc.obstacles
    return Reference(
        lengths=design_lengths(rb.lengths, rb.free, x),
        pose=base_pose(rb.base_position, rb.base_tangent, rb.base_normal),
        r_min=np.asarray(rb.r_min, dtype=float),
        centres=np.asarray(ws.points, dtype=float),
        pitch=float(ws.pitch) if ws.kind == "mesh" else None,
        eps=float(problem.epsilon),
        directions=None if ap is None else np.asarray(ap.directions, dtype=float),
        max_angle=None if ap is None else float(ap.max_angle),
        obstacles=() if obs is None else tuple(o.mesh for o in obs.items),
        clearance=0.0 if obs is None else float(obs.clearance),
    )
