"""Compiled kernels of the torque-minimising IK: reach the target, then descend on its manifold.

Per target p: min_q 1/2 sum_i ||tau_i(q)||^2 s.t. tip(q) = p, |kappa_i| <= 1/R_min,i, with
q = (kappa_1, theta_1, ..., kappa_m, theta_m) in the signed-kappa form (no kappa = 0 bound;
theta free).

Per seed: damped least squares (:func:`_reach`) brings the tip onto p; then Newton's method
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

from core.kinematics import tip_and_jacobian_into
from core.torque.statics import WS_COLS, tip_torques_jac_kernel, tip_torques_kernel

# |kappa| within this fraction of 1/R_min counts as on the bound
BOUND_REL = 1e-12

# reaching the target from a seed: Levenberg-Marquardt iterations, first damping, step bound
REACH_ITER = 200
REACH_LAMBDA0 = 1e-2
REACH_MAX_STEP = 1.0  # rad (scaled variables)
# projecting a trial point back onto the manifold: a few nearly undamped Gauss-Newton steps
PROJECT_ITER = 20
PROJECT_LAMBDA0 = 1e-8
# within this (cm) of the target, the projection's last Gauss-Newton step (residual ~ r^2 / cm)
# is taken unchecked: the trial's torque evaluation checks it
PROJECT_LAST_STEP = 3e-5
# damping of the Levenberg-Marquardt steps: decrease and increase factors, floor, the value a
# rejected step restarts from, and the ceiling past which the step gives up
LM_DECREASE = 0.1
LM_INCREASE = 10.0
LM_MIN = 1e-12
LM_RESTART = 1e-6
LM_MAX = 1e4

# Newton descent on the manifold
DESCENT_MAX_STEP = 1.0  # rad (scaled variables)
FD_STEP = 1e-7  # forward-difference step of the Lagrangian Hessian, scaled variables
RANK_REL = 1e-10  # singular values below this fraction of the largest span no direction
QR_RCOND = 1e-6  # below this ratio of R's diagonal entries an SVD decides the rank instead
RELEASE_REL = 1e-9  # a bound's wrong-sign multiplier must exceed this, relative to |grad|
RELEASES_PER_ITER = 4  # bound releases allowed per descent iteration (no cycling)
EIG_FLOOR_REL = 1e-8  # eigenvalues of the reduced Hessian are at least this x the largest
EIG_FLOOR_ABS = 1e-12
DECREMENT_REL = 1e-12  # Newton decrement below this x (1 + h): converged
POLISH_REL = 1e-6  # a whole convex Newton step from a decrement below this x (1 + h) is the last
ARMIJO = 1e-4  # sufficient-decrease constant of the line search
HALVINGS = 30  # line-search step halvings before giving up
JACOBI_SWEEPS = 50  # sweeps of the small symmetric eigensolver (it needs about 5)
JACOBI_OFF_REL = 1e-32  # converged when the off-diagonal square sum is below this x diagonal's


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
def _mark_bounds(q, kmax, fixed):  # pragma: no cover - numba
    """Fix the curvatures that sit on their bound."""
    for i in range(kmax.shape[0]):
        if abs(q[2 * i]) >= kmax[i] * (1.0 - BOUND_REL):
            fixed[2 * i] = True


@njit(cache=True)
def _dls_step(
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
        if not _dls_step(jac, c0, c1, c2, q, kmax, fixed, dscale, lam, a, rhs, y, use, dx):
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
        _clip(qt, kmax, fixed, False)
        tip_and_jacobian_into(lengths, qt[0::2], qt[1::2], frame0, tipt, jact, ksc)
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
            lam = max(lam * LM_DECREASE, LM_MIN)
        else:
            lam = lam * LM_INCREASE if lam > LM_RESTART else LM_RESTART
            if lam > LM_MAX:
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
def _householder_qr(a, nf, q, r, w, v):  # pragma: no cover - numba
    """a[:nf] (nf, 3) = q r with q[:nf, :nf] orthogonal and r (3, 3) upper triangular
    (nf >= 3); w (>= nf, 3) and v (>= nf,) are scratch.

    Returns min |r_kk| / max |r_kk|, 0 when a column vanishes.
    """
    for i in range(nf):
        for j in range(3):
            w[i, j] = a[i, j]
    for i in range(nf):
        for j in range(nf):
            q[i, j] = 1.0 if i == j else 0.0
    for k in range(3):
        norm = 0.0
        for i in range(k, nf):
            norm += w[i, k] * w[i, k]
        norm = np.sqrt(norm)
        if norm == 0.0:
            return 0.0
        alpha = -norm if w[k, k] >= 0.0 else norm
        vv = 0.0
        for i in range(k, nf):
            v[i] = w[i, k] - alpha if i == k else w[i, k]
            vv += v[i] * v[i]
        if vv == 0.0:
            continue
        for j in range(k, 3):
            acc = 0.0
            for i in range(k, nf):
                acc += v[i] * w[i, j]
            f = 2.0 * acc / vv
            for i in range(k, nf):
                w[i, j] -= f * v[i]
        for row in range(nf):
            acc = 0.0
            for i in range(k, nf):
                acc += q[row, i] * v[i]
            f = 2.0 * acc / vv
            for i in range(k, nf):
                q[row, i] -= f * v[i]
    dmin = np.inf
    dmax = 0.0
    for k in range(3):
        for j in range(3):
            r[k, j] = w[k, j] if j >= k else 0.0
        d = abs(w[k, k])
        dmin = min(dmin, d)
        dmax = max(dmax, d)
    return dmin / dmax


@njit(cache=True)
def _linear_scratch(n):  # pragma: no cover - numba
    """Scratch of :func:`_split_range_null` for n variables, allocated once per descent:
    (jt (n, 3), gs (n,), u (n, n), tri (3, 3), pinv (3, 3), w (n, 3), v (n,))."""
    return (
        np.empty((n, 3)), np.empty(n), np.empty((n, n)), np.empty((3, 3)), np.empty((3, 3)),
        np.empty((n, 3)), np.empty(n),
    )  # fmt: skip


@njit(cache=True)
def _split_range_null(jac, grad, dscale, free, nf, lin):  # pragma: no cover - numba
    """Orthonormal bases of the scaled free Jacobian's row space and null space, into the
    scratch lin (see :func:`_linear_scratch`); returns rank.

    The first ``rank`` columns of u[:nf, :nf] span the constraint normals, the rest the
    manifold's tangent space; pinv[:, :rank] maps range coordinates to the tip, so that the
    multipliers are -pinv u_r^T g and the min-norm step onto tip + c is -u_r pinv^T c. gs[:nf]
    is the scaled free gradient. A Householder QR serves the well-conditioned case; an SVD
    decides the rank when the Jacobian is nearly singular.
    """
    jt, gs, u, tri, pinv, w, v = lin[0], lin[1], lin[2], lin[3], lin[4], lin[5], lin[6]
    for a in range(nf):
        j = free[a]
        for r in range(3):
            jt[a, r] = jac[r, j] * dscale[j]
        gs[a] = grad[j] * dscale[j]
    if nf >= 3:
        if _householder_qr(jt, nf, u, tri, w, v) > QR_RCOND:
            # jt = u_r tri, so pinv = tri^-1 (back substitution of the upper triangle)
            pinv[:, :] = 0.0
            for k in range(2, -1, -1):
                pinv[k, k] = 1.0 / tri[k, k]
                for j in range(k + 1, 3):
                    acc = 0.0
                    for t in range(k + 1, j + 1):
                        acc += tri[k, t] * pinv[t, j]
                    pinv[k, j] = -acc / tri[k, k]
            return 3
    us, sv, vt = np.linalg.svd(jt[:nf])
    u[:nf, :nf] = us
    rank = 0
    for k in range(sv.shape[0]):
        if sv[k] > RANK_REL * sv[0]:
            rank += 1
    for k in range(rank):
        for s in range(3):
            pinv[s, k] = vt[k, s] / sv[k]
    return rank


@njit(cache=True)
def _multipliers(u, rank, pinv, gs, nf, lam):  # pragma: no cover - numba
    """Least-squares multipliers of the tip constraint: lam = -pinv u_r^T g."""
    lam[:] = 0.0
    for k in range(rank):
        coef = 0.0
        for a in range(nf):
            coef += u[a, k] * gs[a]
        for s in range(3):
            lam[s] -= pinv[s, k] * coef


@njit(cache=True)
def _release_wrong_sign(q, grad, jac, lam, dscale, fixed, gl):  # pragma: no cover - numba
    """Free the fixed curvatures whose multiplier says moving inwards lowers h; any freed?"""
    n = q.shape[0]
    for j in range(n):
        gl[j] = grad[j] + jac[0, j] * lam[0] + jac[1, j] * lam[1] + jac[2, j] * lam[2]
    gnorm = 0.0
    for j in range(n):
        gnorm = max(gnorm, abs(grad[j] * dscale[j]))
    released = False
    for i in range(n // 2):
        j = 2 * i
        if fixed[j] and gl[j] * q[j] * dscale[j] > RELEASE_REL * (1.0 + gnorm):
            fixed[j] = False
            released = True
    return released


@njit(cache=True)
def _reduced_gradient(u, gs, rank, nf, nz, gr):  # pragma: no cover - numba
    """gr[:nz]: the gradient's coordinates in the tangent basis u[:nf, rank:nf]."""
    for b in range(nz):
        acc = 0.0
        for a in range(nf):
            acc += u[a, rank + b] * gs[a]
        gr[b] = acc


@njit(cache=True)
def _reduced_hessian(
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
    sc,
):  # pragma: no cover - numba
    """Z^T W Z (nz, nz), symmetrised, for the tangent basis Z = u[:, rank:] and W the
    Lagrangian Hessian in scaled variables: forward differences of the analytic Lagrangian
    gradient along each tangent direction from its value grad + J^T lam at q (nz gradients,
    where central differences need 2 nz and the full W 2 nf). The same evaluations give the
    tip Jacobian's derivatives along the tangent directions, jz[b] (3, 2m), for
    :func:`_curvature_correction`.
    The result goes into hr[:nz, :nz].
    sc holds scratch (qp, gp, g0, tip, jac, tau, jtau, wz (2m, 2m), jz (2m, 3, 2m)) and hr
    (2m, 2m)."""
    qp, gp, g0, tip_s, jac_s, tau, jtau, wz, jz = sc[:9]
    nz = nf - rank
    for j in range(q.shape[0]):
        g0[j] = grad[j] + jac[0, j] * lam[0] + jac[1, j] * lam[1] + jac[2, j] * lam[2]
    for b in range(nz):
        qp[:] = q
        for a in range(nf):
            j = free[a]
            qp[j] = q[j] + FD_STEP * dscale[j] * u[a, rank + b]
        _lagr_grad(
            lengths, frame0, masses, payload, gravity, qp, lam, ws, tip_s, jac_s, tau, jtau, gp
        )
        for a in range(nf):
            k = free[a]
            wz[a, b] = (gp[k] - g0[k]) * dscale[k] / FD_STEP
        for r in range(3):
            for j in range(q.shape[0]):
                jz[b, r, j] = (jac_s[r, j] - jac[r, j]) / FD_STEP
    hr = sc[9]
    for b1 in range(nz):
        for b2 in range(b1, nz):
            acc = 0.0
            for a in range(nf):
                acc += u[a, rank + b1] * wz[a, b2] + u[a, rank + b2] * wz[a, b1]
            hr[b1, b2] = 0.5 * acc
            hr[b2, b1] = 0.5 * acc


@njit(cache=True)
def _sym_eig(a, n, ev, v):  # pragma: no cover - numba
    """Eigenvalues ev[:n] and eigenvectors (the columns of v[:n, :n]) of the small symmetric
    matrix a[:n, :n] by cyclic Jacobi rotations; a is overwritten."""
    for i in range(n):
        for j in range(n):
            v[i, j] = 1.0 if i == j else 0.0
    for _ in range(JACOBI_SWEEPS):
        off = 0.0
        diag = 0.0
        for i in range(n):
            diag += a[i, i] * a[i, i]
            for j in range(i + 1, n):
                off += a[i, j] * a[i, j]
        if off <= JACOBI_OFF_REL * diag or off == 0.0:
            break
        for p in range(n - 1):
            for r in range(p + 1, n):
                apr = a[p, r]
                if apr == 0.0:
                    continue
                # the rotation in the (p, r) plane that zeroes a[p, r]
                tau = (a[r, r] - a[p, p]) / (2.0 * apr)
                t = (1.0 if tau >= 0.0 else -1.0) / (abs(tau) + np.sqrt(1.0 + tau * tau))
                c = 1.0 / np.sqrt(1.0 + t * t)
                s = t * c
                for k in range(n):
                    akp, akr = a[k, p], a[k, r]
                    a[k, p] = c * akp - s * akr
                    a[k, r] = s * akp + c * akr
                for k in range(n):
                    apk, ark = a[p, k], a[r, k]
                    a[p, k] = c * apk - s * ark
                    a[r, k] = s * apk + c * ark
                for k in range(n):
                    vkp, vkr = v[k, p], v[k, r]
                    v[k, p] = c * vkp - s * vkr
                    v[k, r] = s * vkp + c * vkr
    for i in range(n):
        ev[i] = a[i, i]


@njit(cache=True)
def _newton_direction(hr, gr, nz, dz, ev, evec):  # pragma: no cover - numba
    """Tangent Newton step dz[:nz] = -|H|^-1 g (eigenvalues made positive and floored); returns
    the decrement -g . dz it promises and whether H itself was positive definite (no
    eigenvalue flipped or floored: dz is the plain Newton step). ev, evec are scratch."""
    _sym_eig(hr, nz, ev, evec)
    emax = 0.0
    for b in range(nz):
        emax = max(emax, abs(ev[b]))
    efloor = max(EIG_FLOOR_REL * emax, EIG_FLOOR_ABS)
    convex = True
    dz[:nz] = 0.0
    for b in range(nz):
        if ev[b] < efloor:
            convex = False
        coef = 0.0
        for b2 in range(nz):
            coef += evec[b2, b] * gr[b2]
        coef /= max(abs(ev[b]), efloor)
        for b2 in range(nz):
            dz[b2] -= evec[b2, b] * coef
    dec = 0.0
    for b in range(nz):
        dec -= gr[b] * dz[b]
    return dec, convex


@njit(cache=True)
def _tangent_step(
    u, rank, pinv, nf, dz, nz, tip, target, free, dscale, dxf, dq
):  # pragma: no cover - numba
    """dq (2m,): the tangent step Z dz plus the min-norm correction of the current small tip
    residual, bounded to DESCENT_MAX_STEP in scaled variables; returns the bound's factor."""
    c0, c1, c2 = tip[0] - target[0], tip[1] - target[1], tip[2] - target[2]
    for a in range(nf):
        acc = 0.0
        for b in range(nz):
            acc += u[a, rank + b] * dz[b]
        for r in range(rank):
            acc -= u[a, r] * (pinv[0, r] * c0 + pinv[1, r] * c1 + pinv[2, r] * c2)
        dxf[a] = acc
    nd = 0.0
    for a in range(nf):
        nd += dxf[a] * dxf[a]
    nd = np.sqrt(nd)
    scale = 1.0 if nd <= DESCENT_MAX_STEP else DESCENT_MAX_STEP / nd
    dq[:] = 0.0
    for a in range(nf):
        j = free[a]
        dq[j] = scale * dxf[a] * dscale[j]
    return scale


@njit(cache=True)
def _curvature_correction(jz, dz, nz, scale, dq, u, rank, pinv, free, nf, dscale, d2):
    # pragma: no cover - numba
    """d2 (2m,): the min-norm step that cancels the second-order tip change 1/2 dq' D2tip dq
    of the tangent step dq (scale Z dz), from the Jacobian's tangent derivatives jz; the
    line search moves along q + alpha dq + alpha^2 d2, which leaves the manifold by
    O(|dq|^3) instead of O(|dq|^2) and so needs fewer projection steps. Zero where the
    correction would exceed the step itself (far outside the quadratic model)."""
    n = dq.shape[0]
    c0 = c1 = c2 = 0.0
    for b in range(nz):
        w = 0.5 * scale * dz[b]
        for j in range(n):
            c0 += w * jz[b, 0, j] * dq[j]
            c1 += w * jz[b, 1, j] * dq[j]
            c2 += w * jz[b, 2, j] * dq[j]
    d2[:] = 0.0
    n2 = 0.0
    nq = 0.0
    for a in range(nf):
        acc = 0.0
        for r in range(rank):
            acc -= u[a, r] * (pinv[0, r] * c0 + pinv[1, r] * c1 + pinv[2, r] * c2)
        j = free[a]
        d2[j] = acc * dscale[j]
        n2 += acc * acc
        nq += (dq[j] / dscale[j]) ** 2
    if n2 > nq:
        d2[:] = 0.0


@njit(cache=True)
def _line_search(
    lengths, kmax, frame0, masses, payload, gravity, target, q, fixed, dq, d2, h, slope, dscale,
    tol, ws, qt, fixed_t, sc,
):  # fmt: skip  # pragma: no cover - numba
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
        _clip(qt, kmax, fixed_t, True)
        res, _ = _reach(
            lengths, kmax, frame0, target, qt, fixed_t, True, dscale, PROJECT_ITER, loose,
            PROJECT_LAMBDA0, DESCENT_MAX_STEP, ksc, tip_t, jac_t, qs, tips, jacs, dxs,
        )  # fmt: skip
        if tol < res <= loose:
            # the last Gauss-Newton step, checked by the evaluation at its end
            c0, c1, c2 = tip_t[0] - target[0], tip_t[1] - target[1], tip_t[2] - target[2]
            if _dls_step(
                jac_t, c0, c1, c2, qt, kmax, fixed_t, dscale, PROJECT_LAMBDA0, a, rhs, y, use, dxs
            ):
                for j in range(n):
                    qt[j] += dscale[j] * dxs[j]
                _clip(qt, kmax, fixed_t, True)
            ht = _lagr_grad(
                lengths, frame0, masses, payload, gravity, qt, zero3, ws, tip_t, jac_t, tau,
                jtau, grad_t,
            )  # fmt: skip
            res = _norm3(tip_t[0] - target[0], tip_t[1] - target[1], tip_t[2] - target[2])
            if res > tol:  # it fell short: project as usual from there
                res, _ = _reach(
                    lengths, kmax, frame0, target, qt, fixed_t, True, dscale, PROJECT_ITER, tol,
                    PROJECT_LAMBDA0, DESCENT_MAX_STEP, ksc, tip_t, jac_t, qs, tips, jacs, dxs,
                )  # fmt: skip
                if res <= tol:
                    ht = _lagr_grad(
                        lengths, frame0, masses, payload, gravity, qt, zero3, ws, tip_t, jac_t,
                        tau, jtau, grad_t,
                    )  # fmt: skip
        elif res <= tol:
            ht = _lagr_grad(
                lengths, frame0, masses, payload, gravity, qt, zero3, ws, tip_t, jac_t, tau,
                jtau, grad_t,
            )  # fmt: skip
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
        np.empty(n), np.empty(n), np.empty(n), np.empty(3), np.empty((3, n)), np.empty((m, 3)),
        np.empty((3 * m, n)), np.empty((n, n)), np.empty((n, 3, n)), np.empty((n, n)),
    )  # fmt: skip
    hr = hess_sc[9]
    lin = _linear_scratch(n)
    u, pinv, gs = lin[2], lin[4], lin[1]
    gr, dz, ev, evec = np.empty(n), np.empty(n), np.empty(n), np.empty((n, n))
    jz = hess_sc[8]
    d2 = np.empty(n)
    search_sc = (
        np.empty(3), np.empty((3, n)), np.empty(n), np.empty(n), np.empty(3), np.empty((3, n)),
        np.empty(n), tau, jtau, zero3, np.empty((3, 3)), np.empty(3), np.empty(3),
        np.empty(n, dtype=np.bool_), np.empty((m, 15)),
    )  # fmt: skip
    tip_t, jac_t, grad_t = search_sc[0], search_sc[1], search_sc[2]

    _mark_bounds(q, kmax, fixed)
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
            lengths, frame0, masses, payload, gravity, q, grad, jac, lam, u, rank, free, nf,
            dscale, ws, hess_sc,
        )  # fmt: skip
        dec, convex = _newton_direction(hr, gr, nz, dz, ev, evec)
        if dec <= DECREMENT_REL * (1.0 + h):
            break
        scale = _tangent_step(u, rank, pinv, nf, dz, nz, tip, target, free, dscale, dxf, dq)
        _curvature_correction(jz, dz, nz, scale, dq, u, rank, pinv, free, nf, dscale, d2)
        alpha, h_t = _line_search(
            lengths, kmax, frame0, masses, payload, gravity, target, q, fixed, dq, d2, h,
            -scale * dec, dscale, tol, ws, qt, fixed_t, search_sc,
        )  # fmt: skip
        if alpha == 0.0:
            break
        # a whole Newton step from a small decrement on a convex patch lands within about
        # dec^2 of the minimum: only the bounds' multipliers are checked once more
        polished = convex and scale == 1.0 and alpha == 1.0 and dec <= POLISH_REL * (1.0 + h)
        for j in range(n):
            polished = polished and fixed_t[j] == fixed[j]
        q[:] = qt
        fixed[:] = fixed_t
        h = h_t
        tip[:] = tip_t
        jac[:, :] = jac_t
        grad[:] = grad_t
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
            q[:] = seeds[p, s]
            fixed[:] = False
            _clip(q, kmax, fixed, False)
            res, it1 = _reach(
                lengths, kmax, frame0, target, q, fixed, False, dscale, REACH_ITER, tol,
                REACH_LAMBDA0, REACH_MAX_STEP, ksc, tip, jac, qt, tipt, jact, dx,
            )  # fmt: skip
            iters += it1
            if res <= tol:
                h, res, it2 = _descend(
                    lengths, kmax, frame0, masses, payload, gravity, target, q, dscale,
                    max_iter, tol, ws,
                )  # fmt: skip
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
