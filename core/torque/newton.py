"""The Newton step of the torque IK on its solution manifold (core.torque.kernels runs it): the
Lagrangian gradient, the range and null spaces of the tip Jacobian and the bound multipliers,
the reduced gradient and Hessian, the tangent step and its second-order correction. Compiled
kernels; the method is described in core.torque.kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from core.kinematics import copy_vec
from core.torque.statics import tip_torques_jac_kernel

from .linalg import householder_qr, sym_eig
from .tuning import (
    DESCENT_MAX_STEP,
    EIG_FLOOR_ABS,
    EIG_FLOOR_REL,
    FD_STEP,
    QR_RCOND,
    RANK_REL,
    RELEASE_REL,
)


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
def _linear_scratch(n):  # pragma: no cover - numba
    """Scratch of :func:`_split_range_null` for n variables, allocated once per descent:
    (jt (n, 3), gs (n,), u (n, n), tri (3, 3), pinv (3, 3), w (n, 3), v (n,))."""
    return (
        np.empty((n, 3)),
        np.empty(n),
        np.empty((n, n)),
        np.empty((3, 3)),
        np.empty((3, 3)),
        np.empty((n, 3)),
        np.empty(n),
    )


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
        if householder_qr(jt, nf, u, tri, w, v) > QR_RCOND:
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
        copy_vec(qp, q)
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
def _newton_direction(hr, gr, nz, dz, ev, evec):  # pragma: no cover - numba
    """Tangent Newton step dz[:nz] = -|H|^-1 g (eigenvalues made positive and floored); returns
    the decrement -g . dz it promises and whether H itself was positive definite (no
    eigenvalue flipped or floored: dz is the plain Newton step). ev, evec are scratch."""
    sym_eig(hr, nz, ev, evec)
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
