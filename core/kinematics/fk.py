"""Forward kinematics of multi-joint constant-curvature continuum robots (the paper's recursion).

Conventions (docs/METHOD.md, "The robot and its forward kinematics"): joint i has a rigid
base l_b, a spine of length l_s bent with curvature kappa (1/cm, 0 = straight) in the plane
of its normal n_i, and a rigid top l_t.
theta_i rotates the normal carried over from the previous joint (n~_i) about the tangent t_i,
so bending planes are relative from joint to joint.

The frame carried along the chain is (t, n~, w) with w = t x n~. Rotating n~ by theta gives
n = cos(theta) n~ + sin(theta) w and b = t x n = cos(theta) w - sin(theta) n~; after the
spine the new carried frame is (c t + s n, c n - s t, b), so no cross product is needed.

A negative kappa bends towards -n; it is the same arc as (|kappa|, theta + pi) for this joint
(with pi added to the next theta as well). IK uses that signed form internally because it
removes the kappa = 0 bound; :func:`canonical` maps a signed configuration back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

# Below this |phi| = |kappa * l_s| the arc terms use their Taylor series; at phi = 0 they are
# exactly (l_s, 0), the straight limit, with no division.
SERIES_PHI = 1e-3
# the derivative formulas cancel more (a division by phi^2): their series reach further
_DERIV_SERIES_PHI = 0.05


# sin/cos from Cephes' minimax polynomials after a Cody-Waite reduction to [-pi/4, pi/4]
# (about 1 ulp). Written branch-light so the FK block loop stays fast; twice the speed of two
# libm calls, which otherwise bound the FK loop.
_TWO_OVER_PI = 0.63661977236758134308
_PIO2_1 = 1.5707963267341256
_PIO2_2 = 6.077100506506192e-11
_PIO2_3 = 2.0222662487959506e-21


@njit(cache=True, inline="always")
def sincos(x: float) -> tuple[float, float]:
    """(sin x, cos x) for |x| < 1e8, to about one ulp."""
    jf = np.floor(x * _TWO_OVER_PI + 0.5)
    z = ((x - jf * _PIO2_1) - jf * _PIO2_2) - jf * _PIO2_3
    zz = z * z
    ps = z + z * zz * (
        -1.66666666666666307295e-1
        + zz
        * (
            8.33333333332211858878e-3
            + zz
            * (
                -1.98412698295895385996e-4
                + zz
                * (
                    2.75573136213857245213e-6
                    + zz * (-2.50507477628578072866e-8 + zz * 1.58962301576546568060e-10)
                )
            )
        )
    )
    pc = (
        1.0
        - 0.5 * zz
        + zz
        * zz
        * (
            4.16666666666665929218e-2
            + zz
            * (
                -1.38888888888730564116e-3
                + zz
                * (
                    2.48015872888517045348e-5
                    + zz
                    * (
                        -2.75573141792967388112e-7
                        + zz * (2.08757008419747316778e-9 + zz * -1.13585365213876817300e-11)
                    )
                )
            )
        )
    )
    # quadrant of x in float arithmetic and selects: keeps the FK loop free of branches
    q = jf - 4.0 * np.floor(jf * 0.25)
    swap = q == 1.0 or q == 3.0
    s0 = pc if swap else ps
    c0 = ps if swap else pc
    s = -s0 if q >= 2.0 else s0
    c = -c0 if (q == 1.0 or q == 2.0) else c0
    return s, c


@njit(cache=True, inline="always")
def half_angle_terms(phi: float) -> tuple[float, float, float]:
    """cos(phi), sin(phi) and 1 - cos(phi) from one sincos of phi / 2.

    Half-angle form: 1 - cos(phi) = 2 sin^2(phi / 2) has no cancellation anywhere.
    """
    sh, ch = sincos(0.5 * phi)
    s = 2.0 * sh * ch
    omc = 2.0 * sh * sh
    return 1.0 - omc, s, omc


@njit(cache=True, inline="always")
def arc_derivs_series(phi: float, p2: float, l2: float) -> tuple[float, float]:
    """Taylor series of :func:`arc_end_derivs` (p2 = phi^2, l2 = l_s^2), small |phi|."""
    dsk = l2 * phi * (-1.0 / 3.0 + p2 / 30.0 - p2 * p2 / 840.0 + p2 * p2 * p2 / 45360.0)
    dck = l2 * (0.5 - p2 / 8.0 + p2 * p2 / 144.0 - p2 * p2 * p2 / 5760.0)
    return dsk, dck


@njit(cache=True, inline="always")
def arc_terms(kappa: float, ls: float) -> tuple[float, float, float, float]:
    """cos(phi), sin(phi), sin(phi)/kappa, (1 - cos(phi))/kappa for phi = kappa * ls."""
    phi = kappa * ls
    # one sincos and one division serve all four terms
    c, s, omc = half_angle_terms(phi)
    p2 = phi * phi
    inv = 1.0 / kappa if kappa != 0.0 else 0.0
    small = abs(phi) < SERIES_PHI
    sk = ls * (1.0 - p2 / 6.0 * (1.0 - p2 / 20.0)) if small else s * inv
    ck = ls * phi * (0.5 - p2 / 24.0 * (1.0 - p2 / 30.0)) if small else omc * inv
    return c, s, sk, ck


@njit(cache=True, inline="always")
def arc_end_derivs(phi: float, ls: float) -> tuple[float, float]:
    """d/dkappa of sin(phi)/kappa and (1 - cos phi)/kappa, the spine end's (t, n) coordinates.

    phi = kappa l_s; returns (cm^2, cm^2).
    """
    l2 = ls * ls
    if abs(phi) < _DERIV_SERIES_PHI:
        return arc_derivs_series(phi, phi * phi, l2)
    s, c = sincos(phi)
    sh, _ = sincos(0.5 * phi)
    p2 = phi * phi
    return l2 * (phi * c - s) / p2, l2 * (phi * s - 2.0 * sh * sh) / p2


@njit(cache=True, inline="always")
def arc_terms_and_derivs(kappa: float, ls: float):
    """arc_terms and arc_end_derivs together from one sincos (the Jacobian's inner loop)."""
    phi = kappa * ls
    c, s, omc = half_angle_terms(phi)
    p2 = phi * phi
    l2 = ls * ls
    if abs(phi) < SERIES_PHI:
        sk = ls * (1.0 - p2 / 6.0 * (1.0 - p2 / 20.0))
        ck = ls * phi * (0.5 - p2 / 24.0 * (1.0 - p2 / 30.0))
    else:
        # kappa is 0 here only with a non-finite length (phi NaN): no division by zero
        inv = 1.0 / kappa if kappa != 0.0 else 0.0
        sk = s * inv
        ck = omc * inv
    if abs(phi) < _DERIV_SERIES_PHI:
        dsk, dck = arc_derivs_series(phi, p2, l2)
    else:
        dsk = l2 * (phi * c - s) / p2
        dck = l2 * (phi * s - omc) / p2
    return c, s, sk, ck, dsk, dck


# The carried state's algebra, shared by every compiled walk along the chain (FK, the
# Jacobian, statics, the clearance check) so that all of them compute the same floating-point
# operations in the same order. Vectors are passed and returned as scalar triples.


@njit(cache=True, inline="always")
def frame_state(frame0):
    """The carried state (r, t, n~, w) of a (4, 3) base frame as 12 scalars."""
    return (
        frame0[0, 0],
        frame0[0, 1],
        frame0[0, 2],
        frame0[1, 0],
        frame0[1, 1],
        frame0[1, 2],
        frame0[2, 0],
        frame0[2, 1],
        frame0[2, 2],
        frame0[3, 0],
        frame0[3, 1],
        frame0[3, 2],
    )


@njit(cache=True, inline="always")
def rotate(c, s, ax, ay, az, bx, by, bz):
    """The pair (a, b) turned in its plane by the angle of cosine c and sine s: (c a + s b,
    c b - s a). With theta it gives a joint's (n, b) from (n~, w); with the spine's phi, the
    next tangent and carried normal from (t, n)."""
    return (
        c * ax + s * bx,
        c * ay + s * by,
        c * az + s * bz,
        c * bx - s * ax,
        c * by - s * ay,
        c * bz - s * az,
    )


@njit(cache=True, inline="always")
def along(px, py, pz, a, tx, ty, tz):
    """p + a t."""
    return px + a * tx, py + a * ty, pz + a * tz


@njit(cache=True, inline="always")
def plane_point(px, py, pz, a, tx, ty, tz, d, nx, ny, nz):
    """p + a t + d n, summed left to right: (p + a t) + d n."""
    return px + a * tx + d * nx, py + a * ty + d * ny, pz + a * tz + d * nz


@njit(cache=True, inline="always")
def joint_step(lb, ls, lt, kappa, ct, st, rx, ry, rz, tx, ty, tz, ux, uy, uz, wx, wy, wz):
    """One joint of the recursion on the carried state (r, t, n~, w); returns the next state."""
    c, s, sk, ck = arc_terms(kappa, ls)
    nx, ny, nz, bx, by, bz = rotate(ct, st, ux, uy, uz, wx, wy, wz)
    r2x, r2y, r2z = plane_point(rx, ry, rz, lb + sk + lt * c, tx, ty, tz, ck + lt * s, nx, ny, nz)
    t2x, t2y, t2z, u2x, u2y, u2z = rotate(c, s, tx, ty, tz, nx, ny, nz)
    return r2x, r2y, r2z, t2x, t2y, t2z, u2x, u2y, u2z, bx, by, bz


BLOCK = 256  # samples per pass of the FK block loop: the block's 12 state rows stay in L1


@njit(cache=True)
def tips_block(lengths, kT, cT, sT, frame0, q0, nb, st):  # pragma: no cover - numba
    """Tips of samples q0 .. q0 + nb - 1 of joint-major (m, N) arrays into st[0:3, :nb].

    st : (12, >= nb) scratch for the chain state (r, t, n~, w) of the block. The state is
    advanced joint by joint over the whole block, so the inner loop runs over samples and
    compiles to SIMD code (about 4x a per-sample loop); without reassociation its results
    are bit for bit those of the per-sample recursion.
    """
    m = lengths.shape[0]
    if (
        lengths.shape[1] != 3
        or kT.shape[0] != m
        or cT.shape != kT.shape
        or sT.shape != kT.shape
        or frame0.shape[0] != 4
        or frame0.shape[1] != 3
        or st.shape[0] != 12
        or nb < 0
        or nb > st.shape[1]
        or q0 < 0
        or q0 + nb > kT.shape[1]
    ):
        raise ValueError("tips_block: array shapes do not match")
    for j in range(12):
        v = frame0[j // 3, j % 3]
        for q in range(nb):
            st[j, q] = v
    s0, s1, s2, s3, s4, s5 = st[0], st[1], st[2], st[3], st[4], st[5]
    s6, s7, s8, s9, s10, s11 = st[6], st[7], st[8], st[9], st[10], st[11]
    for i in range(m):
        lb, ls, lt = lengths[i, 0], lengths[i, 1], lengths[i, 2]
        kr, cr, sr = kT[i, q0 : q0 + nb], cT[i, q0 : q0 + nb], sT[i, q0 : q0 + nb]
        for q in range(nb):
            (
                s0[q],
                s1[q],
                s2[q],
                s3[q],
                s4[q],
                s5[q],
                s6[q],
                s7[q],
                s8[q],
                s9[q],
                s10[q],
                s11[q],
            ) = joint_step(
                lb,
                ls,
                lt,
                kr[q],
                cr[q],
                sr[q],
                s0[q],
                s1[q],
                s2[q],
                s3[q],
                s4[q],
                s5[q],
                s6[q],
                s7[q],
                s8[q],
                s9[q],
                s10[q],
                s11[q],
            )


@njit(cache=True)
def tips_kernel(lengths, kT, cT, sT, frame0, out):  # pragma: no cover - numba
    """Tips (N, 3) into out from joint-major (m, N) kappa, cos and sin theta."""
    n = kT.shape[1]
    if out.shape[0] != n or out.shape[1] != 3:
        raise ValueError("tips kernel: out must have shape (N, 3)")
    st = np.empty((12, BLOCK))
    for q0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - q0)
        tips_block(lengths, kT, cT, sT, frame0, q0, nb, st)
        for q in range(nb):
            out[q0 + q, 0] = st[0, q]
            out[q0 + q, 1] = st[1, q]
            out[q0 + q, 2] = st[2, q]


@njit(cache=True)
def tip_and_jacobian(lengths, kappa, theta, frame0, tip, jac):  # pragma: no cover - numba
    """Tip (3,) and its Jacobian (3, 2m) w.r.t. (kappa_1, theta_1, ..., kappa_m, theta_m).

    Rotating theta_i turns everything past joint i's base about t_i through r_b,i; changing
    kappa_i moves the spine's end point e_i and turns the distal chain about b_i at rate l_s,i.
    """
    tip_and_jacobian_into(lengths, kappa, theta, frame0, tip, jac, np.empty((lengths.shape[0], 15)))


@njit(cache=True)
def tip_and_jacobian_into(lengths, kappa, theta, frame0, tip, jac, sc):  # pragma: no cover
    """tip_and_jacobian with a caller's (m, 15) scratch array: IK calls it every iteration."""
    m = lengths.shape[0]
    if (
        lengths.shape[1] != 3
        or kappa.shape[0] != m
        or theta.shape[0] != m
        or frame0.shape[0] != 4
        or frame0.shape[1] != 3
        or tip.shape[0] != 3
        or jac.shape[0] != 3
        or jac.shape[1] != 2 * m
        or sc.shape[0] != m
        or sc.shape[1] != 15
    ):
        raise ValueError("tip_and_jacobian: array shapes do not match")
    # per joint: r_b (0:3), t (3:6), b (6:9), e (9:12), de/dkappa (12:15)
    rx, ry, rz, tx, ty, tz, ux, uy, uz, wx, wy, wz = frame_state(frame0)
    for i in range(m):
        lb, ls, lt = lengths[i, 0], lengths[i, 1], lengths[i, 2]
        c, s, sk, ck, dsk, dck = arc_terms_and_derivs(kappa[i], ls)
        st, ct = sincos(theta[i])
        nx, ny, nz, bx, by, bz = rotate(ct, st, ux, uy, uz, wx, wy, wz)
        sc[i, 0], sc[i, 1], sc[i, 2] = rx, ry, rz
        sc[i, 3], sc[i, 4], sc[i, 5] = tx, ty, tz
        sc[i, 6], sc[i, 7], sc[i, 8] = bx, by, bz
        ex, ey, ez = plane_point(rx, ry, rz, lb + sk, tx, ty, tz, ck, nx, ny, nz)
        sc[i, 9], sc[i, 10], sc[i, 11] = ex, ey, ez
        sc[i, 12] = dsk * tx + dck * nx
        sc[i, 13] = dsk * ty + dck * ny
        sc[i, 14] = dsk * tz + dck * nz
        t2x, t2y, t2z, ux, uy, uz = rotate(c, s, tx, ty, tz, nx, ny, nz)
        rx, ry, rz = along(ex, ey, ez, lt, t2x, t2y, t2z)
        tx, ty, tz = t2x, t2y, t2z
        wx, wy, wz = bx, by, bz
    tip[0] = rx
    tip[1] = ry
    tip[2] = rz
    for i in range(m):
        dx = rx - sc[i, 0]
        dy = ry - sc[i, 1]
        dz = rz - sc[i, 2]
        t0, t1, t2 = sc[i, 3], sc[i, 4], sc[i, 5]
        jac[0, 2 * i + 1] = t1 * dz - t2 * dy
        jac[1, 2 * i + 1] = t2 * dx - t0 * dz
        jac[2, 2 * i + 1] = t0 * dy - t1 * dx
        ls = lengths[i, 1]
        dx = rx - sc[i, 9]
        dy = ry - sc[i, 10]
        dz = rz - sc[i, 11]
        b0, b1, b2 = sc[i, 6], sc[i, 7], sc[i, 8]
        jac[0, 2 * i] = sc[i, 12] + ls * (b1 * dz - b2 * dy)
        jac[1, 2 * i] = sc[i, 13] + ls * (b2 * dx - b0 * dz)
        jac[2, 2 * i] = sc[i, 14] + ls * (b0 * dy - b1 * dx)


def base_frame(base_position, base_tangent, base_normal) -> np.ndarray:
    """(4, 3) array [r_b, t_b, n_b, t_b x n_b] from a base pose, validated and normalised.

    The normal is made orthogonal to the tangent (Gram-Schmidt); zero, non-finite or
    parallel vectors raise ValueError.
    """
    r = np.asarray(base_position, dtype=float)
    t = np.asarray(base_tangent, dtype=float)
    n = np.asarray(base_normal, dtype=float)
    for name, v in (("base_position", r), ("base_tangent", t), ("base_normal", n)):
        if v.shape != (3,):
            raise ValueError(f"{name} must be a 3-vector, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite, got {v.tolist()}")
    tn = np.linalg.norm(t)
    nn = np.linalg.norm(n)
    if tn == 0.0:
        raise ValueError("base_tangent must be non-zero")
    if nn == 0.0:
        raise ValueError("base_normal must be non-zero")
    t = t / tn
    n = n / nn
    n = n - np.dot(n, t) * t
    if np.linalg.norm(n) < 1e-9:
        raise ValueError("base_normal must not be parallel to base_tangent")
    n = n / np.linalg.norm(n)
    return np.stack([r, t, n, np.cross(t, n)])


def check_lengths(lengths) -> np.ndarray:
    """(m, 3) float array of [base, spine, top] lengths in cm, validated."""
    arr = np.asarray(lengths, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ValueError(f"lengths must have shape (m, 3) [base, spine, top], got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError("lengths must be finite and non-negative")
    return np.ascontiguousarray(arr)


def check_r_min(r_min, m: int) -> np.ndarray:
    """(m,) minimum bend radii in cm, validated: positive, finite, and 1 / r_min finite."""
    arr = np.asarray(r_min, dtype=float).reshape(-1)
    if arr.shape != (m,):
        raise ValueError(f"r_min must hold {m} radii (one per joint), got {arr.size}")
    with np.errstate(divide="ignore", over="ignore"):
        ok = np.isfinite(arr) & (arr > 0) & np.isfinite(1.0 / arr)
    if not np.all(ok):
        raise ValueError(f"r_min must be positive and finite (cm), got {arr.tolist()}")
    return arr


def forward(*, lengths, kappa, theta, base_position, base_tangent, base_normal) -> np.ndarray:
    """Tip positions of N configurations.

    lengths : (m, 3) float, cm, rows [l_b, l_s, l_t]
    kappa : (N, m) float, 1/cm (0 = straight)
    theta : (N, m) float, rad
    base_* : 3-vectors (normalised here)
    returns : (N, 3) float, cm
    """
    return forward_from(lengths, kappa, theta, base_frame(base_position, base_tangent, base_normal))


def forward_from(lengths, kappa, theta, frame0: np.ndarray) -> np.ndarray:
    """:func:`forward` with the base given as a (4, 3) frame from :func:`base_frame`, used
    as it is (the evaluations call this many times per design with the problem's frame)."""
    lengths = check_lengths(lengths)
    if np.shape(frame0) != (4, 3):
        raise ValueError(f"frame0 must be a (4, 3) base frame, got shape {np.shape(frame0)}")
    kappa = np.ascontiguousarray(kappa, dtype=float)
    theta = np.asarray(theta, dtype=float)
    m = lengths.shape[0]
    if kappa.ndim != 2 or kappa.shape[1] != m:
        raise ValueError(f"kappa must have shape (N, {m}), got {kappa.shape}")
    if theta.shape != kappa.shape:
        raise ValueError(f"theta must have shape {kappa.shape} like kappa, got {theta.shape}")
    out = np.empty((kappa.shape[0], 3))
    tips_kernel(
        lengths,
        np.ascontiguousarray(kappa.T),
        np.ascontiguousarray(np.cos(theta).T),
        np.ascontiguousarray(np.sin(theta).T),
        np.ascontiguousarray(frame0, dtype=float),
        out,
    )
    return out


def canonical(kappa, theta) -> tuple[np.ndarray, np.ndarray]:
    """Map signed curvatures to kappa >= 0, theta in [0, 2 pi) with the same shape of robot.

    Flipping joint i's normal (theta_i + pi) and its curvature's sign gives the same arc but
    flips the normal carried to joint i + 1, which theta_{i+1} + pi undoes.
    """
    k = np.array(kappa, dtype=float, copy=True)
    th = np.array(theta, dtype=float, copy=True)
    squeeze = k.ndim == 1
    k = np.ascontiguousarray(np.atleast_2d(k))
    th = np.ascontiguousarray(np.atleast_2d(th))
    if k.ndim != 2 or th.shape != k.shape:
        raise ValueError(f"kappa {k.shape} and theta {th.shape} must have one (N, m) shape")
    _canonical_rows(k, th)
    if squeeze:
        return k[0], th[0]
    return k, th


@njit(cache=True)
def _canonical_rows(k, th):  # pragma: no cover - numba
    """canonical in place on (N, m) rows; NaN stays NaN."""
    two_pi = 2.0 * np.pi
    m = k.shape[1]
    for p in range(k.shape[0]):
        for i in range(m):
            if k[p, i] < 0.0:
                k[p, i] = -k[p, i]
                th[p, i] += np.pi
                if i + 1 < m:
                    th[p, i + 1] += np.pi
        for i in range(m):
            a = np.mod(th[p, i], two_pi)
            # mod rounds tiny negative angles up to exactly 2 pi
            th[p, i] = 0.0 if a >= two_pi else a


@dataclass
class Centerline:
    """One configuration drawn: points along the centre line and each joint's base frame.

    points : (P, 3) float, cm, from the base to the tip
    joint_start : (m + 1,) int, index in points where joint i begins (last = P)
    frames : (m + 1, 4, 3) float, [r, t, n~, w] at each joint base and at the tip
    """

    points: np.ndarray
    joint_start: np.ndarray
    frames: np.ndarray

    @property
    def tip(self) -> np.ndarray:
        return self.points[-1]


def centerline(
    *, lengths, kappa, theta, base_position, base_tangent, base_normal, samples_per_arc=16
) -> Centerline:
    """Centre-line points and frames of one configuration (kappa, theta : (m,))."""
    lengths = check_lengths(lengths)
    frame = base_frame(base_position, base_tangent, base_normal)
    kappa = np.asarray(kappa, dtype=float).reshape(-1)
    theta = np.asarray(theta, dtype=float).reshape(-1)
    m = lengths.shape[0]
    if kappa.shape != (m,) or theta.shape != (m,):
        raise ValueError(f"kappa and theta must have shape ({m},) for one configuration")
    r, t, u, w = (frame[j].copy() for j in range(4))
    pts: list[np.ndarray] = []
    starts = []
    frames = []
    for i in range(m):
        lb, ls, lt = lengths[i]
        frames.append(np.stack([r, t, u, w]))
        starts.append(len(pts))
        n = math.cos(theta[i]) * u + math.sin(theta[i]) * w
        b = math.cos(theta[i]) * w - math.sin(theta[i]) * u
        pts.append(r.copy())
        a = r + lb * t
        pts.append(a)
        for s_ in np.linspace(0.0, ls, samples_per_arc + 1)[1:]:
            _, _, sk, ck = arc_terms(kappa[i], s_)
            pts.append(a + sk * t + ck * n)
        c, s, sk, ck = arc_terms(kappa[i], ls)
        e = a + sk * t + ck * n
        t2 = c * t + s * n
        r = e + lt * t2
        pts.append(r.copy())
        u = c * n - s * t
        t = t2
        w = b
    frames.append(np.stack([r, t, u, w]))
    starts.append(len(pts))
    return Centerline(np.array(pts), np.array(starts), np.array(frames))
