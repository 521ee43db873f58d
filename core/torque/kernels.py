"""Compiled kernels of the torque-minimising IK: reach the target, then descend on its manifold.

Per target p: min_q 1/2 sum_i ||tau_i(q)||^2 s.t. tip(q) = p, |kappa_i| <= 1/R_min,i, with
q = (kappa_1, theta_1, ..., kappa_m, theta_m) in the signed-kappa form (no kappa = 0 bound;
theta free).

Per seed: damped least squares (:func:`reach_target`) brings the tip onto p; then Newton's method
on the solution manifold {tip(q) = p} (:func:`_descend`): the tangent step solves the reduced
KKT system with the reduced Lagrangian Hessian (forward differences of the analytic Lagrangian
gradient along the tangent directions), eigenvalues made positive; trial points follow the arc
that also cancels the step's second-order tip change, are projected back onto the manifold
(min-norm Gauss-Newton) and accepted on an Armijo decrease of the torque objective, so
iterates stay feasible and h decreases monotonically. A whole Newton step from a small
decrement on a convex patch is the last one. Active curvature bounds are fixed and released
when their multiplier has the wrong sign. The best seed wins (:func:`solve_batch_kernel`).

Steps are taken in scaled variables (kappa_i l_s,i, theta_i): both are angles in radians, so
one step bound and one finite-difference step suit every variable; ``dscale`` maps them back.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from core.kinematics import copy_mat, copy_vec
from core.torque.statics import WS_COLS, tip_torques_kernel

from .linalg import norm3
from .newton import (
    _curvature_correction,
    _lagr_grad,
    _linear_scratch,
    _multipliers,
    _newton_direction,
    _reduced_gradient,
    _reduced_hessian,
    _release_wrong_sign,
    _split_range_null,
    _tangent_step,
)
from .reach import clip_bounds, dls_step, mark_bounds, reach_target
from .tuning import (
    ARMIJO,
    DECREMENT_REL,
    DESCENT_MAX_STEP,
    HALVINGS,
    POLISH_REL,
    PROJECT_ITER,
    PROJECT_LAMBDA0,
    PROJECT_LAST_STEP,
    REACH_ITER,
    REACH_LAMBDA0,
    REACH_MAX_STEP,
    RELEASES_PER_ITER,
)


@njit(cache=True)
def _all_finite(h, grad, jac):  # pragma: no cover - numba
    if not np.isfinite(h):
        return False
    for j in range(grad.shape[0]):
        if not (np.isfinite(grad[j]) and np.isfinite(jac[0, j])):
            return False
        if not (np.isfinite(jac[1, j]) and np.isfinite(jac[2, j])):
            return False
    return True


@njit(cache=True)
def _free_indices(fixed, free):  # pragma: no cover - numba
    """free[:nf] = the unfixed variables; returns nf."""
    nf = 0
    for j in range(fixed.shape[0]):
        if not fixed[j]:
            free[nf] = j
            nf += 1
    return nf


@njit(cache=True)
def _line_search(
    lengths,
    kmax,
    frame0,
    masses,
    payload,
    gravity,
    target,
    q,
    fixed,
    dq,
    d2,
    h,
    slope,
    dscale,
    tol,
    ws,
    qt,
    fixed_t,
    sc,
):  # pragma: no cover - numba
    """Backtracking along the arc q + alpha dq + alpha^2 d2, each trial projected back onto
    the manifold: the first with an Armijo decrease of h goes into (qt, fixed_t), its tip,
    tip Jacobian and gradient of h into sc's (tip_t, jac_t, grad_t), so the descent need not
    evaluate them again. Returns (alpha, h there), alpha 0 if no trial passes.
    sc holds those and scratch (tip_t, jac_t, grad_t, qs, tips, jacs, dxs, tau, jtau, zero3,
    a (3, 3), rhs, y (3,), use (2m,) bool, ksc (m, 15))."""
    tip_t, jac_t, grad_t, qs, tips, jacs, dxs, tau, jtau, zero3, a, rhs, y, use, ksc = sc
    n = q.shape[0]
    loose = max(tol, PROJECT_LAST_STEP)
    alpha = 1.0
    for _ in range(HALVINGS):
        for j in range(n):
            qt[j] = q[j] + alpha * (dq[j] + alpha * d2[j])
            fixed_t[j] = fixed[j]
        clip_bounds(qt, kmax, fixed_t, True)
        res, _ = reach_target(
            lengths,
            kmax,
            frame0,
            target,
            qt,
            fixed_t,
            True,
            dscale,
            PROJECT_ITER,
            loose,
            PROJECT_LAMBDA0,
            DESCENT_MAX_STEP,
            ksc,
            tip_t,
            jac_t,
            qs,
            tips,
            jacs,
            dxs,
        )
        if tol < res <= loose:
            # the last Gauss-Newton step, checked by the evaluation at its end
            c0, c1, c2 = tip_t[0] - target[0], tip_t[1] - target[1], tip_t[2] - target[2]
            if dls_step(
                jac_t, c0, c1, c2, qt, kmax, fixed_t, dscale, PROJECT_LAMBDA0, a, rhs, y, use, dxs
            ):
                for j in range(n):
                    qt[j] += dscale[j] * dxs[j]
                clip_bounds(qt, kmax, fixed_t, True)
            ht = _lagr_grad(
                lengths,
                frame0,
                masses,
                payload,
                gravity,
                qt,
                zero3,
                ws,
                tip_t,
                jac_t,
                tau,
                jtau,
                grad_t,
            )
            res = norm3(tip_t[0] - target[0], tip_t[1] - target[1], tip_t[2] - target[2])
            if res > tol:  # it fell short: project as usual from there
                res, _ = reach_target(
                    lengths,
                    kmax,
                    frame0,
                    target,
                    qt,
                    fixed_t,
                    True,
                    dscale,
                    PROJECT_ITER,
                    tol,
                    PROJECT_LAMBDA0,
                    DESCENT_MAX_STEP,
                    ksc,
                    tip_t,
                    jac_t,
                    qs,
                    tips,
                    jacs,
                    dxs,
                )
                if res <= tol:
                    ht = _lagr_grad(
                        lengths,
                        frame0,
                        masses,
                        payload,
                        gravity,
                        qt,
                        zero3,
                        ws,
                        tip_t,
                        jac_t,
                        tau,
                        jtau,
                        grad_t,
                    )
        elif res <= tol:
            ht = _lagr_grad(
                lengths,
                frame0,
                masses,
                payload,
                gravity,
                qt,
                zero3,
                ws,
                tip_t,
                jac_t,
                tau,
                jtau,
                grad_t,
            )
        if res <= tol and ht <= h + ARMIJO * alpha * slope:
            return alpha, ht
        alpha *= 0.5
    return 0.0, h


@njit(cache=True)
def _descend(
    lengths, kmax, frame0, masses, payload, gravity, target, q, dscale, max_iter, tol, ws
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
    zero3 = np.zeros(3)
    lam = np.zeros(3)
    fixed = np.zeros(n, dtype=np.bool_)
    fixed_t = np.zeros(n, dtype=np.bool_)
    qt = np.empty(n)
    dxf = np.empty(n)
    dq = np.empty(n)
    free = np.empty(n, dtype=np.int64)
    hess_sc = (
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(3),
        np.empty((3, n)),
        np.empty((m, 3)),
        np.empty((3 * m, n)),
        np.empty((n, n)),
        np.empty((n, 3, n)),
        np.empty((n, n)),
    )
    hr = hess_sc[9]
    lin = _linear_scratch(n)
    u, pinv, gs = lin[2], lin[4], lin[1]
    gr, dz, ev, evec = np.empty(n), np.empty(n), np.empty(n), np.empty((n, n))
    jz = hess_sc[8]
    d2 = np.empty(n)
    search_sc = (
        np.empty(3),
        np.empty((3, n)),
        np.empty(n),
        np.empty(n),
        np.empty(3),
        np.empty((3, n)),
        np.empty(n),
        tau,
        jtau,
        zero3,
        np.empty((3, 3)),
        np.empty(3),
        np.empty(3),
        np.empty(n, dtype=np.bool_),
        np.empty((m, 15)),
    )
    tip_t, jac_t, grad_t = search_sc[0], search_sc[1], search_sc[2]

    mark_bounds(q, kmax, fixed)
    h = _lagr_grad(
        lengths, frame0, masses, payload, gravity, q, zero3, ws, tip, jac, tau, jtau, grad
    )
    it = 0
    releases = 0
    polished = False
    # absurd inputs (lengths near the float range) give non-finite torques: stop there
    while it < max_iter and _all_finite(h, grad, jac):
        it += 1
        nf = _free_indices(fixed, free)
        rank = _split_range_null(jac, grad, dscale, free, nf, lin)
        _multipliers(u, rank, pinv, gs, nf, lam)
        if releases < RELEASES_PER_ITER * max_iter and _release_wrong_sign(
            q, grad, jac, lam, dscale, fixed, gl
        ):
            releases += 1
            it -= 1
            continue
        nz = nf - rank
        if nz == 0 or polished:
            break
        _reduced_gradient(u, gs, rank, nf, nz, gr)
        _reduced_hessian(
            lengths,
            frame0,
            masses,
            payload,
            gravity,
            q,
            grad,
            jac,
            lam,
            u,
            rank,
            free,
            nf,
            dscale,
            ws,
            hess_sc,
        )
        dec, convex = _newton_direction(hr, gr, nz, dz, ev, evec)
        if dec <= DECREMENT_REL * (1.0 + h):
            break
        scale = _tangent_step(u, rank, pinv, nf, dz, nz, tip, target, free, dscale, dxf, dq)
        _curvature_correction(jz, dz, nz, scale, dq, u, rank, pinv, free, nf, dscale, d2)
        alpha, h_t = _line_search(
            lengths,
            kmax,
            frame0,
            masses,
            payload,
            gravity,
            target,
            q,
            fixed,
            dq,
            d2,
            h,
            -scale * dec,
            dscale,
            tol,
            ws,
            qt,
            fixed_t,
            search_sc,
        )
        if alpha == 0.0:
            break
        # a whole Newton step from a small decrement on a convex patch lands within about
        # dec^2 of the minimum: only the bounds' multipliers are checked once more
        polished = convex and scale == 1.0 and alpha == 1.0 and dec <= POLISH_REL * (1.0 + h)
        for j in range(n):
            polished = polished and fixed_t[j] == fixed[j]
        copy_vec(q, qt)
        copy_vec(fixed, fixed_t)
        h = h_t
        copy_vec(tip, tip_t)
        copy_mat(jac, jac_t)
        copy_vec(grad, grad_t)
    res = norm3(tip[0] - target[0], tip[1] - target[1], tip[2] - target[2])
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
    tol,
    q_out,
    h_out,
    res_out,
    it_out,
):  # pragma: no cover - numba
    """Fast torque IK for targets (P, 3) from seeds (P, S, 2m) (signed kappa, theta).

    Writes the best configuration per target into q_out (P, 2m) (on target to tol if any seed
    got there, least torque first; else the least residual), h_out, res_out (cm), it_out.
    """
    m = lengths.shape[0]
    npt = targets.shape[0]
    ns = seeds.shape[1]
    n = 2 * m
    # the loops below index without bounds checks: refuse arrays that disagree
    if lengths.shape[1] != 3 or kmax.shape[0] != m or masses.shape[0] != m:
        raise ValueError("lengths (m, 3), kmax (m,) and masses (m,) disagree in shape")
    if frame0.shape[0] != 4 or frame0.shape[1] != 3 or gravity.shape[0] != 3:
        raise ValueError("frame0 must have shape (4, 3) and gravity (3,)")
    if targets.shape[1] != 3 or seeds.shape[0] != npt or seeds.shape[2] != n:
        raise ValueError("targets (P, 3) and seeds (P, S, 2m) disagree in shape")
    if q_out.shape[0] != npt or q_out.shape[1] != n:
        raise ValueError("q_out must have shape (P, 2m)")
    if h_out.shape[0] != npt or res_out.shape[0] != npt or it_out.shape[0] != npt:
        raise ValueError("h_out, res_out and it_out must have shape (P,)")
    ws = np.zeros((m + 1, WS_COLS))
    ksc = np.empty((m, 15))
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
            copy_vec(q, seeds[p, s])
            fixed[:] = False
            clip_bounds(q, kmax, fixed, False)
            res, it1 = reach_target(
                lengths,
                kmax,
                frame0,
                target,
                q,
                fixed,
                False,
                dscale,
                REACH_ITER,
                tol,
                REACH_LAMBDA0,
                REACH_MAX_STEP,
                ksc,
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


@njit(cache=True)
def nearest_kernel(points, targets, idx):  # pragma: no cover - numba
    """idx (P, S): per target (P, 3), the indices of its S nearest points (N, 3), nearest
    first (ties: the lower index). Non-finite points are never chosen; -1 fills a row that
    has fewer than S finite points."""
    if points.ndim != 2 or points.shape[1] != 3 or targets.shape[1] != 3:
        raise ValueError("points and targets must have shape (N, 3) and (P, 3)")
    if idx.shape[0] != targets.shape[0]:
        raise ValueError("idx must have one row per target")
    ns = idx.shape[1]
    best = np.empty(ns)
    for p in range(targets.shape[0]):
        x, y, z = targets[p, 0], targets[p, 1], targets[p, 2]
        for k in range(ns):
            best[k] = np.inf
            idx[p, k] = -1
        for i in range(points.shape[0]):
            dx, dy, dz = points[i, 0] - x, points[i, 1] - y, points[i, 2] - z
            d2 = dx * dx + dy * dy + dz * dz
            if not d2 < best[ns - 1]:  # also drops NaN
                continue
            k = ns - 1
            while k > 0 and d2 < best[k - 1]:
                best[k] = best[k - 1]
                idx[p, k] = idx[p, k - 1]
                k -= 1
            best[k] = d2
            idx[p, k] = i
