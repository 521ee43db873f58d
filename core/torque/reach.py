"""The first stage of the compiled torque IK: damped least squares (Levenberg-Marquardt) from a
seed onto the target, curvatures clipped to their bounds (core.torque.kernels)."""

from __future__ import annotations

import numpy as np
from numba import njit

from core.kinematics import copy_mat, copy_vec, tip_and_jacobian_into

from .linalg import chol_solve3, norm3
from .tuning import BOUND_REL, LM_DECREASE, LM_INCREASE, LM_MAX, LM_MIN, LM_RESTART


@njit(cache=True)
def clip_bounds(q, kmax, fixed, mark):  # pragma: no cover - numba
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
def mark_bounds(q, kmax, fixed):  # pragma: no cover - numba
    """Fix the curvatures that sit on their bound."""
    for i in range(kmax.shape[0]):
        if abs(q[2 * i]) >= kmax[i] * (1.0 - BOUND_REL):
            fixed[2 * i] = True


@njit(cache=True)
def dls_step(
    jac, c0, c1, c2, q, kmax, fixed, dscale, lam, a, rhs, y, use, dx
):  # pragma: no cover - numba
    """Damped least-squares step dx (scaled) towards -c over the unfixed variables.

    A curvature on its bound whose step points outwards is left out and the step solved
    again once. False when the damped normal matrix is not positive definite.
    """
    n = q.shape[0]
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
        ok = chol_solve3(a, rhs, y)
        if not ok:
            break
        for j in range(n):
            if use[j]:
                dx[j] = dscale[j] * (jac[0, j] * y[0] + jac[1, j] * y[1] + jac[2, j] * y[2])
            else:
                dx[j] = 0.0
        if attempt == 1:
            break
        again = False
        for i in range(kmax.shape[0]):
            j = 2 * i
            if use[j] and abs(q[j]) >= kmax[i] * (1.0 - BOUND_REL) and dx[j] * q[j] > 0:
                use[j] = False
                again = True
        if not again:
            break
    return ok


@njit(cache=True)
def reach_target(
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
    ksc,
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
    dscale (2m,) maps scaled steps (angles: theta, kappa l_s) to q; ksc (m, 15) is the tip
    kernel's scratch (kinematics.tip_and_jacobian_into: no centroids, which the tip does not
    need); tip, jac, qt, tipt, jact, dx are scratch. Returns (|c|, iterations).
    """
    n = q.shape[0]
    m = n // 2
    tip_and_jacobian_into(lengths, q[0::2], q[1::2], frame0, tip, jac, ksc)
    c0, c1, c2 = tip[0] - target[0], tip[1] - target[1], tip[2] - target[2]
    f = norm3(c0, c1, c2)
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
        if not dls_step(jac, c0, c1, c2, q, kmax, fixed, dscale, lam, a, rhs, y, use, dx):
            lam = max(lam * LM_INCREASE, LM_RESTART)
            if lam > LM_MAX:
                break
            continue
        nd = 0.0
        for j in range(n):
            nd += dx[j] * dx[j]
        nd = np.sqrt(nd)
        sc = 1.0 if nd <= max_step else max_step / nd
        for j in range(n):
            qt[j] = q[j] + sc * dscale[j] * dx[j]
        clip_bounds(qt, kmax, fixed, False)
        tip_and_jacobian_into(lengths, qt[0::2], qt[1::2], frame0, tipt, jact, ksc)
        t0, t1, t2 = tipt[0] - target[0], tipt[1] - target[1], tipt[2] - target[2]
        ft = norm3(t0, t1, t2)
        if ft < f:
            if persistent:
                for i in range(m):
                    if abs(qt[2 * i]) >= kmax[i]:
                        fixed[2 * i] = True
            copy_vec(q, qt)
            copy_vec(tip, tipt)
            copy_mat(jac, jact)
            c0, c1, c2, f = t0, t1, t2, ft
            lam = max(lam * LM_DECREASE, LM_MIN)
        else:
            lam = lam * LM_INCREASE if lam > LM_RESTART else LM_RESTART
            if lam > LM_MAX:
                break
    return f, it
