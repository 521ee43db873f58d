"""Torque-minimising inverse kinematics (paper Eq. opt): fast numba solver and scipy reference."""

# Per target p: min_q 1/2 sum_i ||tau_i(q)||^2 s.t. tip(q) = p, |kappa_i| <= 1/R_min,i, with
# q = (kappa_1, theta_1, ..., kappa_m, theta_m) in the signed-kappa form (no kappa = 0 bound;
# theta free); results are returned canonical (kappa >= 0, theta in [0, 2 pi)).
#
# Fast solver, per seed: damped least squares brings the tip onto p; then Newton's method on
# the solution manifold {tip(q) = p}: the tangent step solves the reduced KKT system with the
# Lagrangian Hessian (central differences of the analytic Lagrangian gradient), eigenvalues
# made positive; each trial point is projected back onto the manifold (min-norm Gauss-Newton)
# and accepted on an Armijo decrease of the torque objective, so iterates stay feasible and h
# decreases monotonically. Active curvature bounds are fixed and released when their
# multiplier has the wrong sign. The best seed wins. The reference is scipy's trust-constr.

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import BFGS, Bounds, NonlinearConstraint, minimize

from core import kinematics, statics
from core.statics import (
    DEFAULT_GRAVITY,
    WS_COLS,
    tip_jac_kernel,
    tip_torques_jac_kernel,
    tip_torques_kernel,
)

# Iterates count as on the manifold below this tip error (cm).
TOL_ON_TARGET = 1e-9
DEFAULT_SEEDS = 8
DEFAULT_POOL = 4096
_BOUND_REL = 1e-12  # |kappa| within this fraction of 1/R_min counts as on the bound


@dataclass
class TorqueIKResult:
    """Per-target results (P targets, m joints).

    kappa, theta : (P, m) canonical configuration (1/cm >= 0, rad in [0, 2 pi))
    tip : (P, 3) cm, residual : (P,) cm = |tip - p|
    cost : (P,) N m, sum_i ||tau_i||; half_sq : (P,) N^2 m^2, 1/2 sum_i ||tau_i||^2
    success : (P,) bool, residual <= eps
    iterations : (P,) int, solver iterations summed over seeds (fast: reach + descent steps)
    seconds : wall time of the solve, seed generation included
    """

    kappa: np.ndarray
    theta: np.ndarray
    tip: np.ndarray
    residual: np.ndarray
    cost: np.ndarray
    half_sq: np.ndarray
    success: np.ndarray
    iterations: np.ndarray
    seconds: float = 0.0

    @property
    def feasible(self) -> bool:
        """Every target reached within eps."""
        return bool(np.all(self.success))

    @property
    def total_cost(self) -> float:
        """Sum over targets of sum_i ||tau_i|| (N m): the total_min_torque objective."""
        return float(np.sum(self.cost))

    def to_dict(self) -> dict:
        """JSON-friendly lists."""
        return {
            "kappa": self.kappa.tolist(),
            "theta": self.theta.tolist(),
            "tip": self.tip.tolist(),
            "residual": self.residual.tolist(),
            "cost": self.cost.tolist(),
            "half_sq": self.half_sq.tolist(),
            "success": self.success.tolist(),
            "iterations": self.iterations.tolist(),
            "seconds": self.seconds,
            "total_cost": self.total_cost,
            "feasible": self.feasible,
        }


# ----------------------------------------------------------------------------- numba kernels


@njit(cache=True, inline="always")
def _norm3(c0, c1, c2):  # pragma: no cover - numba
    return np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)


@njit(cache=True)
def _chol_solve3(a, b, out):  # pragma: no cover - numba
    """Solve the SPD 3x3 system a out = b by Cholesky; False if a is not positive definite."""
    l00 = a[0, 0]
    if l00 <= 0.0:
        return False
    l00 = np.sqrt(l00)
    l10 = a[1, 0] / l00
    l20 = a[2, 0] / l00
    d1 = a[1, 1] - l10 * l10
    if d1 <= 0.0:
        return False
    l11 = np.sqrt(d1)
    l21 = (a[2, 1] - l20 * l10) / l11
    d2 = a[2, 2] - l20 * l20 - l21 * l21
    if d2 <= 0.0:
        return False
    l22 = np.sqrt(d2)
    y0 = b[0] / l00
    y1 = (b[1] - l10 * y0) / l11
    y2 = (b[2] - l20 * y0 - l21 * y1) / l22
    out[2] = y2 / l22
    out[1] = (y1 - l21 * out[2]) / l11
    out[0] = (y0 - l10 * out[1] - l20 * out[2]) / l00
    return True


@njit(cache=True)
def _clip(q, kmax, fixed, mark):  # pragma: no cover - numba
    """Clip signed curvatures to [-kmax, kmax]; with mark, clipped ones become fixed."""
    for i in range(kmax.shape[0]):
        k = q[2 * i]
        if k > kmax[i]:
            q[2 * i] = kmax[i]
            if mark:
                fixed[2 * i] = True
        elif k < -kmax[i]:
            q[2 * i] = -kmax[i]
            if mark:
                fixed[2 * i] = True


@njit(cache=True)
def _reach(
    lengths,
    kmax,
    frame0,
    target,
    q,
    fixed,
    persistent,
    dscale,
    max_it,
    tol,
    lam0,
    max_step,
    ws,
    tip,
    jac,
    qt,
    tipt,
    jact,
    dx,
):  # pragma: no cover - numba
    """Damped least squares (Levenberg-Marquardt) on |tip(q) - p| over the unfixed variables.

    q (2m,) is updated in place. Curvatures are clipped to their bounds; a variable on its
    bound whose step points outwards is left out of that step. With persistent, a curvature
    clipped in an accepted step stays fixed (used when projecting onto the manifold).
    dscale (2m,) maps scaled steps (angles: theta, kappa l_s) to q. Returns (|c|, iterations).
    """
    n = q.shape[0]
    m = n // 2
    tip_jac_kernel(lengths, q[0::2], q[1::2], frame0, ws, tip, jac)
    c0, c1, c2 = tip[0] - target[0], tip[1] - target[1], tip[2] - target[2]
    f = _norm3(c0, c1, c2)
    lam = lam0
    a = np.empty((3, 3))
    rhs = np.empty(3)
    y = np.empty(3)
    use = np.empty(n, dtype=np.bool_)
    it = 0
    while it < max_it:
        if f <= tol:
            break
        it += 1
        for j in range(n):
            use[j] = not fixed[j]
        ok = False
        for attempt in range(2):
            for r in range(3):
                for s in range(3):
                    acc = 0.0
                    for j in range(n):
                        if use[j]:
                            acc += jac[r, j] * jac[s, j] * dscale[j] * dscale[j]
                    a[r, s] = acc
            tr = (a[0, 0] + a[1, 1] + a[2, 2]) / 3.0 + 1e-300
            d = lam * lam * tr
            a[0, 0] += d
            a[1, 1] += d
            a[2, 2] += d
            rhs[0], rhs[1], rhs[2] = -c0, -c1, -c2
            ok = _chol_solve3(a, rhs, y)
            if not ok:
                break
            for j in range(n):
                if use[j]:
                    dx[j] = dscale[j] * (jac[0, j] * y[0] + jac[1, j] * y[1] + jac[2, j] * y[2])
                else:
                    dx[j] = 0.0
            if attempt == 1:
                break
            # curvatures on a bound with the step pointing outwards: leave them out
            again = False
            for i in range(m):
                j = 2 * i
                if use[j] and abs(q[j]) >= kmax[i] * (1.0 - _BOUND_REL) and dx[j] * q[j] > 0:
                    use[j] = False
                    again = True
            if not again:
                break
        if not ok:
            lam = max(lam * 10.0, 1e-6)
            if lam > 1e4:
                break
            continue
        nd = 0.0
        for j in range(n):
            nd += dx[j] * dx[j]
        nd = np.sqrt(nd)
        sc = 1.0 if nd <= max_step else max_step / nd
        for j in range(n):
            qt[j] = q[j] + sc * dscale[j] * dx[j]
        for i in range(m):
            k = qt[2 * i]
            if k > kmax[i]:
                qt[2 * i] = kmax[i]
            elif k < -kmax[i]:
                qt[2 * i] = -kmax[i]
        tip_jac_kernel(lengths, qt[0::2], qt[1::2], frame0, ws, tipt, jact)
        t0, t1, t2 = tipt[0] - target[0], tipt[1] - target[1], tipt[2] - target[2]
        ft = _norm3(t0, t1, t2)
        if ft < f:
            if persistent:
                for i in range(m):
                    if abs(qt[2 * i]) >= kmax[i]:
                        fixed[2 * i] = True
            q[:] = qt
            tip[:] = tipt
            jac[:, :] = jact
            c0, c1, c2, f = t0, t1, t2, ft
            lam = max(lam * 0.1, 1e-12)
        else:
            lam = lam * 10.0 if lam > 1e-6 else 1e-6
            if lam > 1e4:
                break
    return f, it


@njit(cache=True)
def _lagr_grad(
    lengths, frame0, masses, payload, gravity, q, lam, ws, tip, jac, tau, jtau, out
):  # pragma: no cover - numba
    """out (2m,) = grad h(q) + J(q)^T lam (lam fixed); returns h."""
    n = q.shape[0]
    m = n // 2
    h = tip_torques_jac_kernel(
        lengths, q[0::2], q[1::2], frame0, masses, payload, gravity, ws, tip, jac, tau, jtau
    )
    for j in range(n):
        acc = jac[0, j] * lam[0] + jac[1, j] * lam[1] + jac[2, j] * lam[2]
        for i in range(m):
            acc += (
                jtau[3 * i, j] * tau[i, 0]
                + jtau[3 * i + 1, j] * tau[i, 1]
                + jtau[3 * i + 2, j] * tau[i, 2]
            )
        out[j] = acc
    return h


@njit(cache=True)
def _descend(
    lengths,
    kmax,
    frame0,
    masses,
    payload,
    gravity,
    target,
    q,
    dscale,
    max_iter,
    tol,
    fd_step,
    max_step,
    ws,
):  # pragma: no cover - numba
    """Newton descent of h on the manifold tip(q) = p from a point on it (q updated in place).

    Returns (h, |tip - p|, iterations).
    """
    n = q.shape[0]
    m = n // 2
    tip = np.empty(3)
    jac = np.empty((3, n))
    tau = np.empty((m, 3))
    jtau = np.empty((3 * m, n))
    grad = np.empty(n)
    gl = np.empty(n)
    gp = np.empty(n)
    gm = np.empty(n)
    zero3 = np.zeros(3)
    lam = np.zeros(3)
    fixed = np.zeros(n, dtype=np.bool_)
    fixed_t = np.zeros(n, dtype=np.bool_)
    qt = np.empty(n)
    qp = np.empty(n)
    dxf = np.empty(n)
    dq = np.empty(n)
    free = np.empty(n, dtype=np.int64)
    # scratch for the projections
    tip2 = np.empty(3)
    jac2 = np.empty((3, n))
    qs = np.empty(n)
    tips = np.empty(3)
    jacs = np.empty((3, n))
    dxs = np.empty(n)
    tip3 = np.empty(3)
    jac3 = np.empty((3, n))
    tau3 = np.empty((m, 3))
    jtau3 = np.empty((3 * m, n))
    w = np.empty((n, n))

    for i in range(m):
        if abs(q[2 * i]) >= kmax[i] * (1.0 - _BOUND_REL):
            fixed[2 * i] = True
    h = _lagr_grad(
        lengths, frame0, masses, payload, gravity, q, zero3, ws, tip, jac, tau, jtau, grad
    )
    it = 0
    releases = 0
    while it < max_iter:
        it += 1
        nf = 0
        for j in range(n):
            if not fixed[j]:
                free[nf] = j
                nf += 1
        # scaled free Jacobian transpose (nf, 3) and gradient; SVD gives range and null space
        jt = np.empty((nf, 3))
        gs = np.empty(nf)
        for a in range(nf):
            j = free[a]
            for r in range(3):
                jt[a, r] = jac[r, j] * dscale[j]
            gs[a] = grad[j] * dscale[j]
        u, sv, vt = np.linalg.svd(jt)
        rank = 0
        for r in range(sv.shape[0]):
            if sv[r] > 1e-10 * sv[0]:
                rank += 1
        # least-squares multipliers: lam = -V_r S_r^-1 U_r^T g
        lam[:] = 0.0
        for r in range(rank):
            coef = 0.0
            for a in range(nf):
                coef += u[a, r] * gs[a]
            coef /= sv[r]
            for s in range(3):
                lam[s] -= vt[r, s] * coef
        for j in range(n):
            gl[j] = grad[j] + jac[0, j] * lam[0] + jac[1, j] * lam[1] + jac[2, j] * lam[2]
        # release bounds whose multiplier has the wrong sign (moving inwards lowers h)
        gnorm = 0.0
        for j in range(n):
            gnorm = max(gnorm, abs(grad[j] * dscale[j]))
        released = False
        if releases < 4 * max_iter:
            for i in range(m):
                j = 2 * i
                if fixed[j] and gl[j] * q[j] * dscale[j] > 1e-9 * (1.0 + gnorm):
                    fixed[j] = False
                    released = True
        if released:
            releases += 1
            it -= 1
            continue
        nz = nf - rank
        if nz == 0:
            break
        # reduced gradient
        gr = np.empty(nz)
        for b in range(nz):
            acc = 0.0
            for a in range(nf):
                acc += u[a, rank + b] * gs[a]
            gr[b] = acc
        # Lagrangian Hessian over the free variables (scaled), central differences
        for b in range(nf):
            j = free[b]
            qp[:] = q
            qp[j] = q[j] + fd_step * dscale[j]
            _lagr_grad(
                lengths, frame0, masses, payload, gravity, qp, lam, ws, tip3, jac3, tau3, jtau3, gp
            )
            qp[j] = q[j] - fd_step * dscale[j]
            _lagr_grad(
                lengths, frame0, masses, payload, gravity, qp, lam, ws, tip3, jac3, tau3, jtau3, gm
            )
            for a in range(nf):
                k = free[a]
                w[a, b] = (gp[k] - gm[k]) * dscale[k] / (2.0 * fd_step)
        hr = np.empty((nz, nz))
        for b1 in range(nz):
            for b2 in range(nz):
                acc = 0.0
                for a1 in range(nf):
                    za = u[a1, rank + b1]
                    if za == 0.0:
                        continue
                    for a2 in range(nf):
                        acc += za * 0.5 * (w[a1, a2] + w[a2, a1]) * u[a2, rank + b2]
                hr[b1, b2] = acc
        ev, evec = np.linalg.eigh(hr)
        emax = 0.0
        for b in range(nz):
            emax = max(emax, abs(ev[b]))
        efloor = max(1e-8 * emax, 1e-12)
        dz = np.zeros(nz)
        for b in range(nz):
            coef = 0.0
            for b2 in range(nz):
                coef += evec[b2, b] * gr[b2]
            coef /= max(abs(ev[b]), efloor)
            for b2 in range(nz):
                dz[b2] -= evec[b2, b] * coef
        dec = 0.0
        for b in range(nz):
            dec -= gr[b] * dz[b]
        if dec <= 1e-15 * (1.0 + h):
            break
        # tangent step (plus the min-norm correction of the current small residual)
        c0, c1, c2 = tip[0] - target[0], tip[1] - target[1], tip[2] - target[2]
        for a in range(nf):
            acc = 0.0
            for b in range(nz):
                acc += u[a, rank + b] * dz[b]
            for r in range(rank):
                corr = (vt[r, 0] * c0 + vt[r, 1] * c1 + vt[r, 2] * c2) / sv[r]
                acc -= u[a, r] * corr
            dxf[a] = acc
        nd = 0.0
        for a in range(nf):
            nd += dxf[a] * dxf[a]
        nd = np.sqrt(nd)
        scale = 1.0 if nd <= max_step else max_step / nd
        dq[:] = 0.0
        for a in range(nf):
            j = free[a]
            dq[j] = scale * dxf[a] * dscale[j]
        slope = -scale * dec
        alpha = 1.0
        accepted = False
        ht = h
        for _ in range(30):
            for j in range(n):
                qt[j] = q[j] + alpha * dq[j]
                fixed_t[j] = fixed[j]
            _clip(qt, kmax, fixed_t, True)
            res, _ = _reach(
                lengths,
                kmax,
                frame0,
                target,
                qt,
                fixed_t,
                True,
                dscale,
                20,
                tol,
                1e-8,
                max_step,
                ws,
                tip2,
                jac2,
                qs,
                tips,
                jacs,
                dxs,
            )
            if res <= tol:
                ht = tip_torques_kernel(
                    lengths, qt[0::2], qt[1::2], frame0, masses, payload, gravity, ws, tip3, tau3
                )
                if ht <= h + 1e-4 * alpha * slope:
                    accepted = True
                    break
            alpha *= 0.5
        if not accepted:
            break
        q[:] = qt
        fixed[:] = fixed_t
        h = _lagr_grad(
            lengths, frame0, masses, payload, gravity, q, zero3, ws, tip, jac, tau, jtau, grad
        )
    res = _norm3(tip[0] - target[0], tip[1] - target[1], tip[2] - target[2])
    return h, res, it


@njit(cache=True)
def solve_batch_kernel(
    lengths,
    kmax,
    frame0,
    masses,
    payload,
    gravity,
    targets,
    seeds,
    max_iter,
    reach_iter,
    tol,
    fd_step,
    max_step,
    q_out,
    h_out,
    res_out,
    it_out,
):  # pragma: no cover - numba
    """Fast torque IK for targets (P, 3) from seeds (P, S, 2m) (signed kappa, theta).

    Writes the best configuration per target into q_out (P, 2m) (on target to tol if any seed
    got there, least torque first; else the least residual), h_out, res_out (cm), it_out.
    """
    npt = targets.shape[0]
    ns = seeds.shape[1]
    n = seeds.shape[2]
    m = n // 2
    ws = np.zeros((m + 1, WS_COLS))
    dscale = np.ones(n)
    for i in range(m):
        ls = lengths[i, 1]
        dscale[2 * i] = 1.0 / ls if ls > 0 else 1.0
    q = np.empty(n)
    fixed = np.zeros(n, dtype=np.bool_)
    tip = np.empty(3)
    jac = np.empty((3, n))
    qt = np.empty(n)
    tipt = np.empty(3)
    jact = np.empty((3, n))
    dx = np.empty(n)
    tau = np.empty((m, 3))
    for p in range(npt):
        target = targets[p]
        best_h = np.inf
        best_res = np.inf
        iters = 0
        for s in range(ns):
            q[:] = seeds[p, s]
            fixed[:] = False
            _clip(q, kmax, fixed, False)
            res, it1 = _reach(
                lengths,
                kmax,
                frame0,
                target,
                q,
                fixed,
                False,
                dscale,
                reach_iter,
                tol,
                1e-2,
                1.0,
                ws,
                tip,
                jac,
                qt,
                tipt,
                jact,
                dx,
            )
            iters += it1
            if res <= tol:
                h, res, it2 = _descend(
                    lengths,
                    kmax,
                    frame0,
                    masses,
                    payload,
                    gravity,
                    target,
                    q,
                    dscale,
                    max_iter,
                    tol,
                    fd_step,
                    max_step,
                    ws,
                )
                iters += it2
            else:
                h = tip_torques_kernel(
                    lengths, q[0::2], q[1::2], frame0, masses, payload, gravity, ws, tip, tau
                )
            on = res <= tol
            best_on = best_res <= tol
            if (on and (not best_on or h < best_h)) or (not on and not best_on and res < best_res):
                best_h = h
                best_res = res
                q_out[p] = q
        h_out[p] = best_h
        res_out[p] = best_res
        it_out[p] = iters


# ----------------------------------------------------------------------------- Python API


def _prepare(lengths, r_min, frame0, targets, payload, joint_masses, gravity):
    lengths = kinematics.check_lengths(lengths)
    m = lengths.shape[0]
    frame0 = statics.check_frame(frame0)
    rm = np.asarray(r_min, dtype=float).reshape(-1)
    if rm.shape == (1,) and m > 1:
        rm = np.full(m, rm[0])
    if rm.shape != (m,) or not np.all(rm > 0):
        raise ValueError(f"r_min must be positive with shape ({m},), got {np.shape(r_min)}")
    tg = np.asarray(targets, dtype=float)
    if tg.ndim == 1 and tg.shape == (3,):
        tg = tg[None, :]
    if tg.ndim != 2 or tg.shape[1] != 3:
        raise ValueError(f"targets must have shape (P, 3), got {np.shape(targets)}")
    if not np.all(np.isfinite(tg)):
        raise ValueError("targets must be finite")
    masses = statics.check_masses(joint_masses, m)
    g = statics.check_gravity(gravity)
    return (
        lengths,
        1.0 / rm,
        frame0,
        np.ascontiguousarray(tg),
        statics.check_payload(payload),
        masses,
        g,
    )


def default_seeds(
    lengths, r_min, frame0, targets, n_seeds=DEFAULT_SEEDS, pool=DEFAULT_POOL, rng_seed=0
) -> np.ndarray:
    """Seeds (P, S, 2m) for each target: the S configurations of a fixed random pool whose tips
    are nearest the target (signed kappa uniform in [-1/R_min, 1/R_min], theta in [0, 2 pi)).

    Deterministic for given arguments, so fast and reference solvers can share them.
    """
    lengths = kinematics.check_lengths(lengths)
    frame0 = statics.check_frame(frame0)
    m = lengths.shape[0]
    kmax = 1.0 / np.broadcast_to(np.asarray(r_min, dtype=float).reshape(-1), (m,))
    tg = np.atleast_2d(np.asarray(targets, dtype=float))
    rng = np.random.default_rng(rng_seed)
    kap = rng.uniform(-1.0, 1.0, (pool, m)) * kmax
    th = rng.uniform(0.0, 2 * np.pi, (pool, m))
    tips = kinematics.forward(
        lengths=lengths,
        kappa=kap,
        theta=th,
        base_position=frame0[0],
        base_tangent=frame0[1],
        base_normal=frame0[2],
    )
    d2 = np.sum((tg[:, None, :] - tips[None, :, :]) ** 2, axis=-1)
    s = min(int(n_seeds), pool)
    idx = np.argpartition(d2, s - 1, axis=1)[:, :s]
    order = np.take_along_axis(d2, idx, axis=1).argsort(axis=1)
    idx = np.take_along_axis(idx, order, axis=1)
    seeds = np.empty((tg.shape[0], s, 2 * m))
    seeds[:, :, 0::2] = kap[idx]
    seeds[:, :, 1::2] = th[idx]
    return seeds


def _check_seeds(seeds, lengths, r_min, frame0, targets):
    m = lengths.shape[0]
    if seeds is None:
        return default_seeds(lengths, r_min, frame0, targets)
    s = np.asarray(seeds, dtype=float)
    p = targets.shape[0]
    if s.ndim == 2 and s.shape[1] == 2 * m:  # one seed set shared by every target
        s = np.broadcast_to(s, (p, *s.shape))
    if s.ndim != 3 or s.shape[0] != p or s.shape[2] != 2 * m or s.shape[1] < 1:
        raise ValueError(f"seeds must have shape ({p}, S, {2 * m}), got {np.shape(seeds)}")
    return np.ascontiguousarray(s)


def _result(lengths, frame0, targets, q, payload, masses, g, eps, iterations, seconds):
    """Canonical configurations and their tip, residual and torques, from signed q (P, 2m)."""
    kap, th = kinematics.canonical(q[:, 0::2], q[:, 1::2])
    tips, taus = statics.tip_and_torques(lengths, kap, th, frame0, payload, masses, g)
    half_sq, cost = statics.torque_objective(taus)
    residual = np.linalg.norm(tips - targets, axis=1)
    return TorqueIKResult(
        kappa=kap,
        theta=th,
        tip=tips,
        residual=residual,
        cost=cost,
        half_sq=half_sq,
        success=residual <= eps,
        iterations=np.asarray(iterations, dtype=np.int64),
        seconds=seconds,
    )


def min_torque_ik(
    lengths,
    r_min,
    frame0,
    targets,
    seeds=None,
    payload=1.0,
    joint_masses=1.0,
    gravity=DEFAULT_GRAVITY,
    eps=1.0,
    max_iter=100,
    tol=TOL_ON_TARGET,
) -> TorqueIKResult:
    """Fast (numba) torque-minimising IK for every target.

    lengths (m, 3) cm; r_min (m,) cm; frame0 (4, 3) from kinematics.base_frame; targets (P, 3)
    cm; seeds (P, S, 2m) signed (kappa, theta) per joint, or (S, 2m) shared, or None for
    :func:`default_seeds`; payload kg; joint_masses kg (scalar or (m,)); gravity (3,) m/s^2.
    A target is a success when the best configuration's tip is within eps (cm); the solver
    itself drives the tip to within tol (cm) of it whenever it can.
    """
    t0 = time.perf_counter()
    lengths, kmax, frame0, tg, payload, masses, g = _prepare(
        lengths, r_min, frame0, targets, payload, joint_masses, gravity
    )
    sd = _check_seeds(seeds, lengths, 1.0 / kmax, frame0, tg)
    p, n = tg.shape[0], 2 * lengths.shape[0]
    q = np.zeros((p, n))
    h = np.empty(p)
    res = np.empty(p)
    its = np.zeros(p, dtype=np.int64)
    solve_batch_kernel(
        lengths,
        kmax,
        frame0,
        masses,
        payload,
        g,
        tg,
        sd,
        int(max_iter),
        200,
        float(tol),
        1e-5,
        0.5,
        q,
        h,
        res,
        its,
    )
    seconds = time.perf_counter() - t0
    return _result(lengths, frame0, tg, q, payload, masses, g, eps, its, seconds)


def min_torque_ik_reference(
    lengths,
    r_min,
    frame0,
    targets,
    seeds=None,
    payload=1.0,
    joint_masses=1.0,
    gravity=DEFAULT_GRAVITY,
    eps=1.0,
    max_iter=2000,
    tol=1e-6,
    gtol=1e-8,
    xtol=1e-10,
    hessian="2-point",
    scaled=True,
) -> TorqueIKResult:
    """Reference torque IK with scipy's trust-constr (the paper's solver); same I/O as
    :func:`min_torque_ik`.

    Per target and seed: minimise h(q) (analytic gradient) s.t. tip(q) = p (NonlinearConstraint
    with the analytic Jacobian from kinematics.tip_and_jacobian) and |kappa_i| <= 1/R_min,i
    (Bounds). hessian: "2-point" / "3-point" (finite differences of the analytic gradients) or
    "bfgs" (scipy's quasi-Newton default, several times more iterations). With scaled, the
    variables are (kappa_i l_s,i, theta_i), which cuts trust-constr's iterations about 3x.
    max_iter, gtol, xtol go to trust-constr. The best seed is the least h among those ending
    within tol (cm) of the target, else the least residual.
    """
    lengths, kmax, frame0, tg, payload, masses, g = _prepare(
        lengths, r_min, frame0, targets, payload, joint_masses, gravity
    )
    sd = _check_seeds(seeds, lengths, 1.0 / kmax, frame0, tg)
    m = lengths.shape[0]
    n = 2 * m
    ws = statics.workspace(m)
    tip = np.empty(3)
    jac = np.empty((3, n))
    tau = np.empty((m, 3))
    jtau = np.empty((3 * m, n))

    # optimise over x = q / d with d = (1/l_s, 1, ...): the bend angles kappa l_s and theta,
    # both in radians, so that trust regions and tolerances mean the same for all variables
    d = np.ones(n)
    if scaled:
        d[0::2] = np.where(lengths[:, 1] > 0, 1.0 / np.maximum(lengths[:, 1], 1e-300), 1.0)

    def fun(x):
        qx = np.ascontiguousarray(x * d)
        h = tip_torques_jac_kernel(
            lengths, qx[0::2], qx[1::2], frame0, masses, payload, g, ws, tip, jac, tau, jtau
        )
        return h, (jtau.T @ tau.reshape(-1)) * d

    def tip_of(x):
        qx = np.ascontiguousarray(x * d)
        out = np.empty(3)
        kinematics.tip_and_jacobian(lengths, qx[0::2], qx[1::2], frame0, out, np.empty((3, n)))
        return out

    def tip_jac(x):
        qx = np.ascontiguousarray(x * d)
        out = np.empty((3, n))
        kinematics.tip_and_jacobian(lengths, qx[0::2], qx[1::2], frame0, np.empty(3), out)
        return out * d

    if hessian not in ("2-point", "3-point", "bfgs"):
        raise ValueError(f"hessian must be '2-point', '3-point' or 'bfgs', got {hessian!r}")

    def hess():
        return BFGS() if hessian == "bfgs" else hessian

    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    lo[0::2] = -kmax / d[0::2]
    hi[0::2] = kmax / d[0::2]
    bounds = Bounds(lo, hi)
    q = np.zeros((tg.shape[0], n))
    its = np.zeros(tg.shape[0], dtype=np.int64)
    t0 = time.perf_counter()
    for p in range(tg.shape[0]):
        con = NonlinearConstraint(tip_of, tg[p], tg[p], jac=tip_jac, hess=hess())
        best = (True, np.inf, np.inf)
        for s in range(sd.shape[1]):
            x0 = sd[p, s] / d
            x0[0::2] = np.clip(x0[0::2], lo[0::2], hi[0::2])
            out = minimize(
                fun,
                x0,
                jac=True,
                hess=hess(),
                method="trust-constr",
                constraints=[con],
                bounds=bounds,
                options={"maxiter": int(max_iter), "gtol": gtol, "xtol": xtol},
            )
            x = out.x.copy()
            x[0::2] = np.clip(x[0::2], lo[0::2], hi[0::2])
            its[p] += out.nit
            res = float(np.linalg.norm(tip_of(x) - tg[p]))
            h = float(fun(x)[0])
            key = (res > tol, h if res <= tol else np.inf, res)
            if key < best:
                best = key
                q[p] = x * d
    seconds = time.perf_counter() - t0
    return _result(lengths, frame0, tg, q, payload, masses, g, eps, its, seconds)
