"""Small dense linear algebra inside the compiled torque IK: 3-vector norm, 3x3 Cholesky solve,
Householder QR of a (n, 3) block and cyclic Jacobi eigen-decomposition (no allocation)."""

from __future__ import annotations

import numpy as np
from numba import njit

from .tuning import JACOBI_OFF_REL, JACOBI_SWEEPS


@njit(cache=True, inline="always")
def norm3(c0, c1, c2):  # pragma: no cover - numba
    return np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)


@njit(cache=True)
def chol_solve3(a, b, out):  # pragma: no cover - numba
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
def householder_qr(a, nf, q, r, w, v):  # pragma: no cover - numba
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
def sym_eig(a, n, ev, v):  # pragma: no cover - numba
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
