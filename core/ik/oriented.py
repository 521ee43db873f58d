"""Constrained IK: the tip onto a target, pointing along its approach direction, clear of obstacles.

Five constraints per target (docs/METHOD.md, "Task constraints"): the tip position (3) and
the tip tangent's direction (2). Batched weighted damped least squares over six residual rows:
the position residual as in core.ik (the vector to the target, or to its cube for voxel
targets), and the rotation that brings the tangent t into the cone of half-angle aim around d,
(angle(t, d) - aim) * unit(t x d), weighted by WEIGHT cm per radian. Its Jacobian is the tip
frame's angular velocity with the component along t removed (turning about t does not move
t): column theta_i is t_i, column kappa_i is l_s,i b_i, the axes core.kinematics's position
Jacobian turns the distal chain about. Without an approach direction the rows are the three
of position only. As in core.ik, the solver works in signed curvatures scaled by 1/R_min,
Levenberg-Marquardt-damped and clipped to the bounds, and stops a seed when it is done, stagnates
or runs out of iterations.

With obstacles a seed that ends on target but whose centre line the distance field does not
clear is rejected and the next seed is tried. Results are canonical, replayed through the plain
forward kinematics, the reference tangent and the exact obstacle distances: success means all
three hold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from core.constraints import Obstacles, config_clear, no_geometry, tip_tangents
from core.ik.position import (
    DEFAULT_EPSILON,
    IKCall,
    IKSolution,
    _box_gap,
    _done,
    chain_reach,
    damp,
    keep_best,
    load_seed,
    paced_out,
    scratch,
    seeds_to_try,
)
from core.kinematics import copy_mat, copy_vec, tip_and_jacobian_into

WEIGHT = 10.0  # cm of position residual per radian of direction residual
AIM = 0.9  # the solver aims at this share of max_angle, so a replay lands inside the cone
DONE = 0.98  # a seed stops once its angle is within this share of max_angle


@dataclass
class OrientedIKSolution(IKSolution):
    """IKSolution plus tangent : (P, 3) each solution's unit tip tangent (replayed)."""

    tangent: np.ndarray

    def to_dict(self) -> dict:
        return {**super().to_dict(), "tangent": self.tangent.tolist()}


@njit(cache=True)
def tip_tangent_jacobian_into(lengths, k, th, frame0, tip, tan, jac, sc):  # pragma: no cover
    """Tip (3,), tip tangent (3,) and the (6, 2m) Jacobian: rows 0-2 the tip position's
    (kinematics.tip_and_jacobian_into), rows 3-5 the tip frame's angular velocity."""
    m = lengths.shape[0]
    tip_and_jacobian_into(lengths, k, th, frame0, tip, jac[:3], sc)
    for i in range(m):
        ls = lengths[i, 1]
        for r in range(3):
            jac[3 + r, 2 * i + 1] = sc[i, 3 + r]  # about t_i
            jac[3 + r, 2 * i] = ls * sc[i, 6 + r]  # about b_i at rate l_s
    # t_tip = cos(phi) t_m + sin(phi) n_m, n_m = b_m x t_m (sc: t at 3:6, b at 6:9)
    j = m - 1
    tx, ty, tz = sc[j, 3], sc[j, 4], sc[j, 5]
    bx, by, bz = sc[j, 6], sc[j, 7], sc[j, 8]
    nx = by * tz - bz * ty
    ny = bz * tx - bx * tz
    nz = bx * ty - by * tx
    phi = k[j] * lengths[j, 1]
    c, s = math.cos(phi), math.sin(phi)
    tan[0] = c * tx + s * nx
    tan[1] = c * ty + s * ny
    tan[2] = c * tz + s * nz


@njit(cache=True, inline="always")
def _rotation_gap(tan, dx, dy, dz, aim):  # pragma: no cover - numba
    """Rotation vector (3,) taking t towards the cone of half-angle aim about d, its norm."""
    cx = tan[1] * dz - tan[2] * dy
    cy = tan[2] * dx - tan[0] * dz
    cz = tan[0] * dy - tan[1] * dx
    sn = math.sqrt(cx * cx + cy * cy + cz * cz)
    ang = math.atan2(sn, tan[0] * dx + tan[1] * dy + tan[2] * dz)
    excess = ang - aim
    if excess <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    if sn < 1e-12:  # t opposite d: any axis across t turns it
        ax, ay, az = (1.0, 0.0, 0.0) if abs(tan[0]) < 0.9 else (0.0, 1.0, 0.0)
        cx = tan[1] * az - tan[2] * ay
        cy = tan[2] * ax - tan[0] * az
        cz = tan[0] * ay - tan[1] * ax
        sn = math.sqrt(cx * cx + cy * cy + cz * cz)
        if not sn > 0.0:  # no tangent to turn (a degenerate frame): no rotation step
            return 0.0, 0.0, 0.0, excess
    f = excess / sn
    return cx * f, cy * f, cz * f, excess


@njit(cache=True)
def _chol_solve(a, b, n):  # pragma: no cover - numba
    """Solve the SPD n x n system a y = b in place of b (a overwritten by its factor)."""
    for j in range(n):
        d = a[j, j]
        for p in range(j):
            d -= a[j, p] * a[j, p]
        d = math.sqrt(max(d, 1e-300))
        a[j, j] = d
        for i in range(j + 1, n):
            v = a[i, j]
            for p in range(j):
                v -= a[i, p] * a[j, p]
            a[i, j] = v / d
    for i in range(n):
        v = b[i]
        for p in range(i):
            v -= a[i, p] * b[p]
        b[i] = v / a[i, i]
    for i in range(n - 1, -1, -1):
        v = b[i]
        for p in range(i + 1, n):
            v -= a[p, i] * b[p]
        b[i] = v / a[i, i]


@njit(cache=True)
def _residual(tip, tan, px, py, pz, dx, dy, dz, box_aim, aim, weight, oriented, e):
    # pragma: no cover - numba
    ex, ey, ez, dist = _box_gap(tip[0], tip[1], tip[2], px, py, pz, box_aim)
    e[0], e[1], e[2] = ex, ey, ez
    err2 = dist * dist
    if oriented:
        rx, ry, rz, ang = _rotation_gap(tan, dx, dy, dz, aim)
        e[3], e[4], e[5] = weight * rx, weight * ry, weight * rz
        err2 += (weight * ang) ** 2
    return math.sqrt(err2)


@njit(cache=True)
def constrained_dls_batch(
    lengths,
    kmax,
    frame0,
    targets,
    dirs,
    oriented,
    aim,
    cos_done,
    weight,
    seeds_k,
    seeds_t,
    stop_tol,
    box_aim,
    box_ok,
    max_iter,
    has_obst,
    geo,
    clearance,
    spacing,
    out_k,
    out_t,
    out_it,
):  # pragma: no cover - numba
    """Per target, seeds (P, S, m) in turn until one ends done (and clear); see the module."""
    m = lengths.shape[0]
    n_dof = 2 * m
    rows = 6 if oriented else 3
    reach = chain_reach(lengths)
    tip, jac, jac_ok, sc, k, th, k2, th2 = scratch(m, 6)
    tan = np.empty(3)
    tan_ok = np.empty(3)
    cs = np.empty(m)
    sn = np.empty(m)
    e = np.zeros(6)
    e2 = np.zeros(6)
    a = np.empty((6, 6))
    y = np.empty(6)
    for p in range(targets.shape[0]):
        px, py, pz = targets[p, 0], targets[p, 1], targets[p, 2]
        dx, dy, dz = dirs[p, 0], dirs[p, 1], dirs[p, 2]
        best = np.inf
        iters = 0
        out_k[p, :] = 0.0
        out_t[p, :] = 0.0
        n_seeds = seeds_to_try(frame0, px, py, pz, box_ok, reach, stop_tol, seeds_k.shape[1])
        for s in range(n_seeds):
            load_seed(seeds_k, seeds_t, p, s, k, th)
            tip_tangent_jacobian_into(lengths, k, th, frame0, tip, tan, jac, sc)
            err = _residual(tip, tan, px, py, pz, dx, dy, dz, box_aim, aim, weight, oriented, e)
            done = _done(tip, px, py, pz, box_ok, stop_tol) and (
                not oriented or tan[0] * dx + tan[1] * dy + tan[2] * dz >= cos_done
            )
            lam2 = 1.0
            last_check = err
            for it in range(max_iter):
                if done:
                    break
                iters += 1
                copy_mat(jac_ok, jac)
                copy_vec(tan_ok, tan)
                if oriented:  # drop the turn about t: it does not move the tangent
                    for c in range(n_dof):
                        w = jac[3, c] * tan[0] + jac[4, c] * tan[1] + jac[5, c] * tan[2]
                        for r in range(3):
                            jac[3 + r, c] = weight * (jac[3 + r, c] - w * tan[r])
                for i in range(m):
                    for r in range(rows):
                        jac[r, 2 * i] *= kmax[i]
                for r in range(rows):
                    for c2 in range(r + 1):
                        acc = 0.0
                        for c in range(n_dof):
                            acc += jac[r, c] * jac[c2, c]
                        a[r, c2] = acc
                    a[r, r] += lam2
                for r in range(rows):
                    y[r] = e[r]
                _chol_solve(a, y, rows)
                for i in range(m):
                    du = 0.0
                    dth = 0.0
                    for r in range(rows):
                        du += jac[r, 2 * i] * y[r]
                        dth += jac[r, 2 * i + 1] * y[r]
                    u = min(1.0, max(-1.0, k[i] / kmax[i] + du))
                    k2[i] = u * kmax[i]
                    th2[i] = th[i] + dth
                tip_tangent_jacobian_into(lengths, k2, th2, frame0, tip, tan, jac, sc)
                err2 = _residual(
                    tip, tan, px, py, pz, dx, dy, dz, box_aim, aim, weight, oriented, e2
                )
                accepted = err2 < err
                if accepted:
                    copy_vec(k, k2)
                    copy_vec(th, th2)
                    copy_vec(e, e2)
                    err = err2
                    done = _done(tip, px, py, pz, box_ok, stop_tol) and (
                        not oriented or tan[0] * dx + tan[1] * dy + tan[2] * dz >= cos_done
                    )
                else:
                    copy_mat(jac, jac_ok)
                    copy_vec(tan, tan_ok)
                lam2, quit_seed = damp(lam2, accepted)
                if quit_seed:
                    break
                stop, last_check = paced_out(it, max_iter, err, last_check, 0.0, 0.0)
                if stop:
                    break
            if done and has_obst:
                for i in range(m):
                    cs[i] = math.cos(th[i])
                    sn[i] = math.sin(th[i])
                if not config_clear(lengths, k, cs, sn, frame0, geo, clearance, spacing):
                    done = False  # on target but through an obstacle: try the next seed
                    err = np.inf
            best = keep_best(done, err, best, k, th, out_k, out_t, p)
            if done:
                break
        out_it[p] = iters


def constrained_ik(
    lengths,
    r_min,
    frame0: np.ndarray,
    targets,
    seeds_kappa,
    seeds_theta,
    *,
    directions=None,
    max_angle: float | None = None,
    obstacles: Obstacles | None = None,
    eps: float = DEFAULT_EPSILON,
    stop_tol: float | None = None,
    max_iter: int = 40,
    box_half: float = 0.0,
) -> OrientedIKSolution:
    """Configurations that reach each target, along its direction and clear of obstacles.

    lengths : (m, 3) cm; r_min : (m,) cm; frame0 : (4, 3); targets : (P, 3) cm;
    seeds_kappa, seeds_theta : (P, S, m); directions : (P, 3) unit approach directions and
    max_angle (degrees), or None for position only; obstacles : or None; eps, stop_tol,
    box_half : as core.ik.position_ik. success : the replayed tip meets the position
    criterion, its tangent lies within max_angle of the direction and the exact centre-line
    distances keep the clearance.
    """
    c = IKCall.of(lengths, r_min, targets, seeds_kappa, seeds_theta, eps, stop_tol)
    n = c.n
    oriented = directions is not None
    if oriented:
        dirs = np.ascontiguousarray(directions, dtype=float).reshape(n, 3)
        if max_angle is None or not 0.0 < max_angle <= 180.0:
            raise ValueError("max_angle (degrees in (0, 180]) is needed with directions")
        beta = math.radians(max_angle)
    else:
        dirs = np.zeros((n, 3))
        beta = math.pi
    geo = no_geometry() if obstacles is None else obstacles.geometry(False)
    clr, spc = (0.0, 1.0) if obstacles is None else (obstacles.clearance, obstacles.spacing)
    if n:
        constrained_dls_batch(
            c.lengths,
            c.kmax,
            frame0,
            c.targets,
            dirs,
            oriented,
            AIM * beta,
            math.cos(DONE * beta),
            WEIGHT,
            c.seeds_kappa,
            c.seeds_theta,
            c.stop_tol,
            0.90 * box_half,
            0.98 * box_half,
            int(max_iter),
            obstacles is not None,
            geo,
            clr,
            spc,
            c.kappa,
            c.theta,
            c.iterations,
        )
    kc, tc, tip, residual, success = c.replayed(frame0, eps, box_half)
    out_it = c.iterations
    if not n:
        return OrientedIKSolution(kc, tc, tip, residual, success, out_it, np.zeros((0, 3)))
    lengths = c.lengths
    tangent = tip_tangents(lengths, kc, tc, frame0)
    if oriented:
        success &= np.einsum("ij,ij->i", tangent, dirs) >= math.cos(beta)
    if obstacles is not None and success.any():
        idx = np.flatnonzero(success)
        success[idx] = obstacles.clear(lengths, kc[idx], tc[idx], frame0)
    return OrientedIKSolution(kc, tc, tip, residual, success, out_it, tangent)
