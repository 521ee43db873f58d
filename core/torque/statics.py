"""Static joint torques of continuum robots holding a payload under gravity (docs/METHOD.md)."""

# Joint i's torque is taken at its base r_b,i and comes from every mass distal to that base:
# the payload at the tip and each joint j >= i's mass at the centroid of its centre line (base
# segment, arc and top segment as one uniform curve). Positions cm, masses kg, gravity m/s^2,
# torques N m. With S_i = sum_{j >= i} m_j c_j + m_p tip and M_i = sum_{j >= i} m_j + m_p,
# tau_i = 0.01 (S_i - M_i r_b,i) x g, so one backward pass over the chain gives all of them.
# Curvatures may be signed (negative bends towards -n, as in core.kinematics); every formula
# below holds for either sign and takes the exact straight limit at kappa = 0.

from __future__ import annotations

import numpy as np
from numba import njit

from core.kinematics import (
    along,
    arc_end_derivs,
    arc_terms,
    base_frame,
    check_lengths,
    frame_state,
    plane_point,
    rotate,
    sincos,
)

CM_TO_M = 0.01
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)

# Below this |phi| the centroid and derivative terms use Taylor series (truncation < 1e-16);
# above it the closed forms lose at most ~1e-12 relative to cancellation.
SERIES_PHI = 0.05

# Workspace columns per joint row (rows 0..m-1; row m holds the tip in columns 0:3).
_RB, _T, _N, _B, _E, _DE, _C, _DC, _S, _M, _V = 0, 3, 6, 9, 12, 15, 18, 21, 24, 27, 28
WS_COLS = 32


def scratch(m: int) -> np.ndarray:
    """Scratch array (m + 1, 32) for the kernels below (avoids allocation inside loops)."""
    return np.zeros((m + 1, WS_COLS))


@njit(cache=True, inline="always")
def arc_centroid_terms(phi: float) -> tuple[float, float, float, float]:
    """f, f', g, g' with f = (1 - cos phi) / phi^2 and g = (phi - sin phi) / phi^2.

    The arc's centroid relative to its start a is a + l_s f(phi) t + l_s g(phi) n, i.e.
    t (1 - cos phi) / (kappa phi) + n (1 - sin(phi) / phi) / kappa, and its kappa-derivative is
    l_s^2 (f'(phi) t + g'(phi) n).
    """
    if abs(phi) < SERIES_PHI:
        p2 = phi * phi
        f = 0.5 - p2 / 24.0 + p2 * p2 / 720.0 - p2 * p2 * p2 / 40320.0
        df = phi * (-1.0 / 12.0 + p2 / 180.0 - p2 * p2 / 6720.0)
        g = phi * (1.0 / 6.0 - p2 / 120.0 + p2 * p2 / 5040.0 - p2 * p2 * p2 / 362880.0)
        dg = 1.0 / 6.0 - p2 / 40.0 + p2 * p2 / 1008.0 - p2 * p2 * p2 / 51840.0
        return f, df, g, dg
    s, _ = sincos(phi)
    sh, _ = sincos(0.5 * phi)
    omc = 2.0 * sh * sh  # 1 - cos(phi) without cancellation
    p2 = phi * phi
    f = omc / p2
    g = (phi - s) / p2
    df = (phi * s - 2.0 * omc) / (p2 * phi)
    dg = f - 2.0 * g / phi
    return f, df, g, dg


@njit(cache=True, inline="always")
def _check_chain(lengths, kappa, theta, frame0, ws):  # pragma: no cover - numba
    """Refuse arrays whose shapes disagree: the kernels index them without bounds checks."""
    m = lengths.shape[0]
    if lengths.shape[1] != 3 or kappa.shape[0] != m or theta.shape[0] != m:
        raise ValueError("lengths (m, 3), kappa (m,) and theta (m,) disagree in shape")
    if frame0.shape[0] != 4 or frame0.shape[1] != 3:
        raise ValueError("frame0 must have shape (4, 3)")
    if ws.shape[0] != m + 1 or ws.shape[1] != WS_COLS:
        raise ValueError("ws must have shape (m + 1, 32)")


@njit(cache=True, inline="always")
def _check_torques(m, masses, gravity, tip, tau):  # pragma: no cover - numba
    if masses.shape[0] != m or gravity.shape[0] != 3 or tip.shape[0] != 3:
        raise ValueError("masses must have shape (m,), gravity and tip (3,)")
    if tau.shape[0] != m or tau.shape[1] != 3:
        raise ValueError("tau must have shape (m, 3)")


@njit(cache=True, inline="always")
def _check_jac(m, jac):  # pragma: no cover - numba
    if jac.shape[0] != 3 or jac.shape[1] != 2 * m:
        raise ValueError("jac must have shape (3, 2m)")


@njit(cache=True)
def frames_centroids_kernel(lengths, kappa, theta, frame0, ws):  # pragma: no cover - numba
    """Joint frames, spine ends and centroids of one configuration, with their curvature
    derivatives: one pass along the chain fills ws (m + 1, 32) for the torque kernels.

    Per joint row i: r_b,i, t_i, n_i, b_i, spine end e_i, de_i/dkappa_i, centroid c_i and
    dc_i/dkappa_i (cm, cm per 1/cm); row m columns 0:3 hold the tip (cm).
    """
    _check_chain(lengths, kappa, theta, frame0, ws)
    m = lengths.shape[0]
    rx, ry, rz, tx, ty, tz, ux, uy, uz, wx, wy, wz = frame_state(frame0)
    for i in range(m):
        lb, ls, lt = lengths[i, 0], lengths[i, 1], lengths[i, 2]
        k = kappa[i]
        phi = k * ls
        c, s, sk, ck = arc_terms(k, ls)
        dsk, dck = arc_end_derivs(phi, ls)
        f, df, g, dg = arc_centroid_terms(phi)
        sn, cs = sincos(theta[i])
        nx, ny, nz, bx, by, bz = rotate(cs, sn, ux, uy, uz, wx, wy, wz)
        row = ws[i]
        row[_RB], row[_RB + 1], row[_RB + 2] = rx, ry, rz
        row[_T], row[_T + 1], row[_T + 2] = tx, ty, tz
        row[_N], row[_N + 1], row[_N + 2] = nx, ny, nz
        row[_B], row[_B + 1], row[_B + 2] = bx, by, bz
        # spine start a, spine end e, the turned frame (t2, u2) and the top end
        ax, ay, az = along(rx, ry, rz, lb, tx, ty, tz)
        ex, ey, ez = plane_point(ax, ay, az, sk, tx, ty, tz, ck, nx, ny, nz)
        t2x, t2y, t2z, u2x, u2y, u2z = rotate(c, s, tx, ty, tz, nx, ny, nz)
        row[_E], row[_E + 1], row[_E + 2] = ex, ey, ez
        row[_DE] = dsk * tx + dck * nx
        row[_DE + 1] = dsk * ty + dck * ny
        row[_DE + 2] = dsk * tz + dck * nz
        total = lb + ls + lt
        if total > 0.0:
            # length-weighted mean of the three pieces' centroids
            inv = 1.0 / total
            hb = 0.5 * lb
            ht = 0.5 * lt
            at, an = ls * f, ls * g
            row[_C] = (
                lb * (rx + hb * tx) + ls * (ax + at * tx + an * nx) + lt * (ex + ht * t2x)
            ) * inv
            row[_C + 1] = (
                lb * (ry + hb * ty) + ls * (ay + at * ty + an * ny) + lt * (ey + ht * t2y)
            ) * inv
            row[_C + 2] = (
                lb * (rz + hb * tz) + ls * (az + at * tz + an * nz) + lt * (ez + ht * t2z)
            ) * inv
            # d/dkappa: the arc's own centroid, plus the top riding on e and turning about b
            l2 = ls * ls
            dt_t = l2 * df
            dt_n = l2 * dg
            q = ht * ls
            row[_DC] = (ls * (dt_t * tx + dt_n * nx) + lt * (row[_DE] + q * u2x)) * inv
            row[_DC + 1] = (ls * (dt_t * ty + dt_n * ny) + lt * (row[_DE + 1] + q * u2y)) * inv
            row[_DC + 2] = (ls * (dt_t * tz + dt_n * nz) + lt * (row[_DE + 2] + q * u2z)) * inv
        else:
            # a zero-length joint has its mass at its base point
            row[_C], row[_C + 1], row[_C + 2] = rx, ry, rz
            row[_DC], row[_DC + 1], row[_DC + 2] = 0.0, 0.0, 0.0
        rx, ry, rz = along(ex, ey, ez, lt, t2x, t2y, t2z)
        tx, ty, tz, ux, uy, uz = t2x, t2y, t2z, u2x, u2y, u2z
        wx, wy, wz = bx, by, bz
    ws[m, 0], ws[m, 1], ws[m, 2] = rx, ry, rz


@njit(cache=True, inline="always")
def _moments(masses, payload, gravity, ws, tau):  # pragma: no cover - numba
    """Distal first moments S_i, masses M_i and V_i = S_i - M_i r_b,i into ws; tau (m, 3) N m."""
    m = masses.shape[0]
    sx, sy, sz = payload * ws[m, 0], payload * ws[m, 1], payload * ws[m, 2]
    mt = payload
    ws[m, _S], ws[m, _S + 1], ws[m, _S + 2], ws[m, _M] = sx, sy, sz, mt
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    for i in range(m - 1, -1, -1):
        row = ws[i]
        mi = masses[i]
        sx += mi * row[_C]
        sy += mi * row[_C + 1]
        sz += mi * row[_C + 2]
        mt += mi
        row[_S], row[_S + 1], row[_S + 2], row[_M] = sx, sy, sz, mt
        vx = sx - mt * row[_RB]
        vy = sy - mt * row[_RB + 1]
        vz = sz - mt * row[_RB + 2]
        row[_V], row[_V + 1], row[_V + 2] = vx, vy, vz
        tau[i, 0] = CM_TO_M * (vy * gz - vz * gy)
        tau[i, 1] = CM_TO_M * (vz * gx - vx * gz)
        tau[i, 2] = CM_TO_M * (vx * gy - vy * gx)


@njit(cache=True)
def tip_torques_kernel(
    lengths, kappa, theta, frame0, masses, payload, gravity, ws, tip, tau
):  # pragma: no cover - numba
    """Tip (3,) cm and joint torques tau (m, 3) N m of one configuration, in one pass.

    kappa, theta : (m,) signed curvature 1/cm and rotation rad; masses (m,) kg; payload kg;
    gravity (3,) m/s^2; ws from :func:`workspace`. Returns 1/2 sum_i ||tau_i||^2.
    """
    _check_torques(lengths.shape[0], masses, gravity, tip, tau)
    frames_centroids_kernel(lengths, kappa, theta, frame0, ws)
    m = lengths.shape[0]
    tip[0], tip[1], tip[2] = ws[m, 0], ws[m, 1], ws[m, 2]
    _moments(masses, payload, gravity, ws, tau)
    h = 0.0
    for i in range(m):
        h += tau[i, 0] ** 2 + tau[i, 1] ** 2 + tau[i, 2] ** 2
    return 0.5 * h


@njit(cache=True, inline="always")
def _tip_jac_from_ws(lengths, ws, jac):  # pragma: no cover - numba
    """Tip Jacobian (3, 2m) from a filled workspace (same formulas as kinematics)."""
    m = lengths.shape[0]
    px, py, pz = ws[m, 0], ws[m, 1], ws[m, 2]
    for k in range(m):
        row = ws[k]
        dx, dy, dz = px - row[_RB], py - row[_RB + 1], pz - row[_RB + 2]
        tx, ty, tz = row[_T], row[_T + 1], row[_T + 2]
        jac[0, 2 * k + 1] = ty * dz - tz * dy
        jac[1, 2 * k + 1] = tz * dx - tx * dz
        jac[2, 2 * k + 1] = tx * dy - ty * dx
        ls = lengths[k, 1]
        dx, dy, dz = px - row[_E], py - row[_E + 1], pz - row[_E + 2]
        bx, by, bz = ls * row[_B], ls * row[_B + 1], ls * row[_B + 2]
        jac[0, 2 * k] = row[_DE] + by * dz - bz * dy
        jac[1, 2 * k] = row[_DE + 1] + bz * dx - bx * dz
        jac[2, 2 * k] = row[_DE + 2] + bx * dy - by * dx


@njit(cache=True)
def tip_jac_kernel(lengths, kappa, theta, frame0, ws, tip, jac):  # pragma: no cover - numba
    """Tip (3,) and tip Jacobian (3, 2m) w.r.t. (kappa_1, theta_1, ...) of one configuration."""
    m = lengths.shape[0]
    _check_jac(m, jac)
    if tip.shape[0] != 3:
        raise ValueError("tip must have shape (3,)")
    frames_centroids_kernel(lengths, kappa, theta, frame0, ws)
    tip[0], tip[1], tip[2] = ws[m, 0], ws[m, 1], ws[m, 2]
    _tip_jac_from_ws(lengths, ws, jac)


@njit(cache=True)
def tip_torques_jac_kernel(
    lengths, kappa, theta, frame0, masses, payload, gravity, ws, tip, jac, tau, jtau
):  # pragma: no cover - numba
    """Tip, tip Jacobian (3, 2m), torques (m, 3) and torque Jacobian (3m, 2m) of one config.

    Columns are (kappa_1, theta_1, ..., kappa_m, theta_m); jtau row 3 i + a is component a of
    tau_i. With V_i = S_i - M_i r_b,i: turning theta_k rotates everything past r_b,k about
    t_k, so dV_i = t_k x V_max(i,k); changing kappa_k rotates everything past e_k about b_k at
    rate l_s,k (dV_i = l_s,k b_k x V_i for i > k) and, for i <= k, also moves the distal masses
    with e_k and joint k's own centroid. Returns 1/2 sum_i ||tau_i||^2.
    """
    m = lengths.shape[0]
    _check_jac(m, jac)
    if jtau.shape[0] != 3 * m or jtau.shape[1] != 2 * m:
        raise ValueError("jtau must have shape (3m, 2m)")
    h = tip_torques_kernel(lengths, kappa, theta, frame0, masses, payload, gravity, ws, tip, tau)
    _tip_jac_from_ws(lengths, ws, jac)
    gx, gy, gz = gravity[0], gravity[1], gravity[2]
    for k in range(m):
        rk = ws[k]
        tx, ty, tz = rk[_T], rk[_T + 1], rk[_T + 2]
        ls = lengths[k, 1]
        bx, by, bz = ls * rk[_B], ls * rk[_B + 1], ls * rk[_B + 2]
        # dV_i/dkappa_k for i <= k (the same vector for all those i)
        nxt = ws[k + 1]
        mn = nxt[_M]
        qx = nxt[_S] - mn * rk[_E]
        qy = nxt[_S + 1] - mn * rk[_E + 1]
        qz = nxt[_S + 2] - mn * rk[_E + 2]
        mk = rk[_M] - mn
        ax = mk * rk[_DC] + mn * rk[_DE] + by * qz - bz * qy
        ay = mk * rk[_DC + 1] + mn * rk[_DE + 1] + bz * qx - bx * qz
        az = mk * rk[_DC + 2] + mn * rk[_DE + 2] + bx * qy - by * qx
        for i in range(m):
            ri = ws[max(i, k)]
            vx, vy, vz = ri[_V], ri[_V + 1], ri[_V + 2]
            # theta_k
            dx = ty * vz - tz * vy
            dy = tz * vx - tx * vz
            dz = tx * vy - ty * vx
            jtau[3 * i, 2 * k + 1] = CM_TO_M * (dy * gz - dz * gy)
            jtau[3 * i + 1, 2 * k + 1] = CM_TO_M * (dz * gx - dx * gz)
            jtau[3 * i + 2, 2 * k + 1] = CM_TO_M * (dx * gy - dy * gx)
            # kappa_k
            if i > k:
                dx = by * vz - bz * vy
                dy = bz * vx - bx * vz
                dz = bx * vy - by * vx
            else:
                dx, dy, dz = ax, ay, az
            jtau[3 * i, 2 * k] = CM_TO_M * (dy * gz - dz * gy)
            jtau[3 * i + 1, 2 * k] = CM_TO_M * (dz * gx - dx * gz)
            jtau[3 * i + 2, 2 * k] = CM_TO_M * (dx * gy - dy * gx)
    return h


@njit(cache=True)
def centroids_kernel(lengths, kappa, theta, frame0, out):  # pragma: no cover - numba
    """Joint centroids out (N, m, 3) cm for kappa, theta (N, m)."""
    m = lengths.shape[0]
    n = kappa.shape[0]
    if theta.shape[0] != n or out.shape[0] != n or out.shape[1] != m or out.shape[2] != 3:
        raise ValueError("kappa, theta (N, m) and out (N, m, 3) disagree in shape")
    ws = np.zeros((m + 1, WS_COLS))
    for q in range(kappa.shape[0]):
        frames_centroids_kernel(lengths, kappa[q], theta[q], frame0, ws)
        for i in range(m):
            out[q, i, 0] = ws[i, _C]
            out[q, i, 1] = ws[i, _C + 1]
            out[q, i, 2] = ws[i, _C + 2]


@njit(cache=True)
def torques_batch_kernel(
    lengths, kappa, theta, frame0, masses, payload, gravity, tips, taus
):  # pragma: no cover - numba
    """Tips (N, 3) cm and torques (N, m, 3) N m for kappa, theta (N, m)."""
    m = lengths.shape[0]
    n = kappa.shape[0]
    if theta.shape[0] != n or tips.shape[0] != n or taus.shape[0] != n:
        raise ValueError("kappa, theta (N, m), tips (N, 3) and taus (N, m, 3) disagree in shape")
    ws = np.zeros((m + 1, WS_COLS))
    for q in range(kappa.shape[0]):
        tip_torques_kernel(
            lengths, kappa[q], theta[q], frame0, masses, payload, gravity, ws, tips[q], taus[q]
        )


# ----------------------------------------------------------------------------- public API


def check_frame(frame0) -> np.ndarray:
    """(4, 3) base frame [r_b, t_b, n_b, t_b x n_b] (see kinematics.base_frame), re-validated."""
    f = np.asarray(frame0, dtype=float)
    if f.shape != (4, 3):
        raise ValueError(f"frame0 must have shape (4, 3) [r_b, t_b, n_b, t_b x n_b], got {f.shape}")
    return base_frame(f[0], f[1], f[2])


def check_masses(joint_masses, m: int) -> np.ndarray:
    """(m,) joint masses in kg from a scalar or a length-m sequence."""
    arr = np.asarray(joint_masses, dtype=float)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise ValueError(f"joint_masses must be a scalar or have shape ({m},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError("joint_masses must be finite and non-negative")
    return np.ascontiguousarray(arr)


def check_payload(payload) -> float:
    """Payload mass in kg (finite, >= 0)."""
    p = float(payload)
    if not np.isfinite(p) or p < 0:
        raise ValueError(f"payload must be finite and non-negative, got {payload}")
    return p


def check_gravity(gravity) -> np.ndarray:
    """(3,) gravity vector in m/s^2."""
    g = np.asarray(gravity, dtype=float)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise ValueError(f"gravity must be a finite 3-vector, got shape {g.shape}")
    return np.ascontiguousarray(g)


def _check_configs(kappa, theta, m: int) -> tuple[np.ndarray, np.ndarray, bool]:
    """kappa, theta as contiguous (N, m) arrays; also whether the input was one (m,) config."""
    k = np.asarray(kappa, dtype=float)
    th = np.asarray(theta, dtype=float)
    single = k.ndim == 1
    if single:
        k = k[None, :]
        th = th[None, :] if th.ndim == 1 else th
    if k.ndim != 2 or k.shape[1] != m:
        raise ValueError(f"kappa must have shape (N, {m}) or ({m},), got {np.shape(kappa)}")
    if th.shape != k.shape:
        raise ValueError(f"theta must have shape {k.shape} like kappa, got {np.shape(theta)}")
    return np.ascontiguousarray(k), np.ascontiguousarray(th), single


def joint_centroids(lengths, kappa, theta, frame0) -> np.ndarray:
    """Centroid of each joint's centre line (base, arc and top as one uniform curve).

    lengths (m, 3) cm; kappa, theta (N, m) or (m,) (1/cm, rad; kappa may be signed);
    frame0 (4, 3) from kinematics.base_frame. Returns (N, m, 3) or (m, 3) cm.
    """
    lengths = check_lengths(lengths)
    frame0 = check_frame(frame0)
    k, th, single = _check_configs(kappa, theta, lengths.shape[0])
    out = np.empty((k.shape[0], lengths.shape[0], 3))
    centroids_kernel(lengths, k, th, frame0, out)
    return out[0] if single else out


def tip_and_torques(
    lengths, kappa, theta, frame0, payload=1.0, joint_masses=1.0, gravity=DEFAULT_GRAVITY
) -> tuple[np.ndarray, np.ndarray]:
    """Tips (N, 3) cm and joint torques (N, m, 3) N m (or (3,), (m, 3) for one config).

    tau_i is taken at joint i's base r_b,i from the payload (kg) at the tip and every joint
    j >= i's mass (kg, scalar or (m,)) at its centroid, under gravity (3,) m/s^2.
    """
    lengths = check_lengths(lengths)
    m = lengths.shape[0]
    frame0 = check_frame(frame0)
    k, th, single = _check_configs(kappa, theta, m)
    masses = check_masses(joint_masses, m)
    g = check_gravity(gravity)
    tips = np.empty((k.shape[0], 3))
    taus = np.empty((k.shape[0], m, 3))
    torques_batch_kernel(lengths, k, th, frame0, masses, check_payload(payload), g, tips, taus)
    if single:
        return tips[0], taus[0]
    return tips, taus


def torque_objective(tau) -> tuple[np.ndarray, np.ndarray]:
    """(1/2 sum_i ||tau_i||^2, sum_i ||tau_i||) for torques (..., m, 3) N m; shapes (...)."""
    t = np.asarray(tau, dtype=float)
    if t.ndim < 2 or t.shape[-1] != 3:
        raise ValueError(f"tau must have shape (..., m, 3), got {t.shape}")
    sq = np.sum(t * t, axis=-1)
    return 0.5 * np.sum(sq, axis=-1), np.sum(np.sqrt(sq), axis=-1)
