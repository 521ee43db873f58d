"""Tests for core.kinematics (docs/METHOD.md, the paper's FK recursion).

Three references are written here, independently of the module:

* ``chain_pose``: 4x4 homogeneous transforms, per joint
  Trans(z l_b) Rz(theta) Arc(kappa, l_s) Trans(z l_t) in the local frame (x = n, y = t x n, z = t);
* ``paper_tip``: a literal transcription of the paper's vector recursion with R = 1 / kappa
  (kappa > 0 only);
* ``numpy_tips``: the recursion vectorised over configurations in plain numpy, and
  ``longdouble_tip``, the same in extended precision for the accuracy tests.

Tolerances are in cm unless stated otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from core.kinematics import (
    SERIES_PHI,
    base_frame,
    canonical,
    centerline,
    check_lengths,
    forward,
    sincos,
    tip_and_jacobian,
)

TWO_PI = 2.0 * np.pi
EX = np.array([1.0, 0.0, 0.0])
EY = np.array([0.0, 1.0, 0.0])
EZ = np.array([0.0, 0.0, 1.0])
ORIGIN = np.zeros(3)


# ---------------------------------------------------------------------------------------------
# helpers


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def random_rotation(rng) -> np.ndarray:
    """Uniformly random proper rotation matrix (columns orthonormal, det +1)."""
    q, r = np.linalg.qr(rng.standard_normal((3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_base(rng):
    """(r_b, t_b, n_b): random position in [-100, 100]^3 and a random orthonormal t_b, n_b."""
    q = random_rotation(rng)
    return rng.uniform(-100.0, 100.0, 3), q[:, 0].copy(), q[:, 1].copy()


def random_robot(rng, m, kmax=0.2):
    """Lengths in [0, 40] (some exactly 0), kappa in [0, kmax] (some exactly 0), any theta."""
    lengths = rng.uniform(0.0, 40.0, (m, 3))
    lengths[rng.random((m, 3)) < 0.2] = 0.0
    kappa = rng.uniform(0.0, kmax, m)
    kappa[rng.random(m) < 0.25] = 0.0
    theta = rng.uniform(-TWO_PI, 2.0 * TWO_PI, m)
    return lengths, kappa, theta


def random_centerlines(seed, count=40):
    """count random robots (m cycling through 1, 2, 3, 5 joints) on random bases, with their
    centre lines: (m, lengths, kappa, theta, (r_b, t_b, n_b), centerline) each."""
    rng = np.random.default_rng(seed)
    for j in range(count):
        m = (1, 2, 3, 5)[j % 4]
        lengths, kappa, theta = random_robot(rng, m)
        r, t, n = random_base(rng)
        cl = centerline(
            lengths=lengths,
            kappa=kappa,
            theta=theta,
            base_position=r,
            base_tangent=t,
            base_normal=n,
        )
        yield m, lengths, kappa, theta, (r, t, n), cl


def fk(lengths, kappa, theta, r=ORIGIN, t=EZ, n=EX):
    """forward() for one or several configurations; returns (N, 3)."""
    return forward(
        lengths=lengths,
        kappa=np.atleast_2d(kappa),
        theta=np.atleast_2d(theta),
        base_position=r,
        base_tangent=t,
        base_normal=n,
    )


def _trans_z(d):
    T = np.eye(4)
    T[2, 3] = d
    return T


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


def _arc(k, length):
    """Constant-curvature arc in the local frame: bends in the local x-z plane toward +x."""
    T = np.eye(4)
    if k == 0.0:
        T[2, 3] = length
        return T
    phi = k * length
    c, s = math.cos(phi), math.sin(phi)
    T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]  # rotation about local y by phi
    # (1 - cos phi) / k written as 2 sin^2(phi / 2) / k (same value, no cancellation)
    T[:3, 3] = [2.0 * math.sin(0.5 * phi) ** 2 / k, 0.0, s / k]
    return T


def chain_pose(lengths, kappa, theta, r, t, n):
    """Tip pose (4x4) by the transform chain; columns of the rotation are (n~, t x n~, t)."""
    t = unit(t)
    n = unit(n)
    T = np.eye(4)
    T[:3, 0] = n
    T[:3, 1] = np.cross(t, n)
    T[:3, 2] = t
    T[:3, 3] = r
    for (lb, ls, lt), k, th in zip(lengths, kappa, theta, strict=True):
        T = T @ _trans_z(lb) @ _rot_z(th) @ _arc(k, ls) @ _trans_z(lt)
    return T


def paper_tip(lengths, kappa, theta, r, t, n):
    """Literal transcription of the paper's FK equations (R = 1 / kappa, kappa > 0).

    Returns (r_b,m+1, t_m+1, n~_m+1).
    """
    r_b = np.asarray(r, dtype=float)
    t_i = unit(t)  # t_1 = t_b
    nt_i = unit(n)  # n~_1 = n_b
    prev = None  # (t_{i-1}, n_{i-1}, b_{i-1}, phi_{i-1}) to check the paper's b_i expression
    for (lb, ls, lt), k, th in zip(lengths, kappa, theta, strict=True):
        assert k > 0.0
        R = 1.0 / k
        n_i = nt_i * math.cos(th) + np.cross(t_i, nt_i) * math.sin(th)
        b_i = np.cross(t_i, n_i)
        if prev is not None:
            tp, np_, bp, php = prev
            b_paper = (tp * math.sin(php) - np_ * math.cos(php)) * math.sin(th) + bp * math.cos(th)
            np.testing.assert_allclose(b_i, b_paper, rtol=0, atol=1e-13)
        phi = ls / R
        r_b = (
            r_b
            + (lb + R * math.sin(phi) + lt * math.cos(phi)) * t_i
            + (R - R * math.cos(phi) + lt * math.sin(phi)) * n_i
        )
        prev = (t_i, n_i, b_i, phi)
        t_i, nt_i = (
            t_i * math.cos(phi) + n_i * math.sin(phi),
            n_i * math.cos(phi) - t_i * math.sin(phi),
        )
    return r_b, t_i, nt_i


def numpy_tips(lengths, kappa, theta, r, t, n):
    """The paper's recursion vectorised over N configurations in plain numpy (signed kappa ok)."""
    kappa = np.asarray(kappa, dtype=float)
    theta = np.asarray(theta, dtype=float)
    N = kappa.shape[0]
    t = unit(t)
    n = unit(n - np.dot(n, t) * unit(t))
    rr = np.tile(np.asarray(r, dtype=float), (N, 1))
    tt = np.tile(t, (N, 1))
    uu = np.tile(n, (N, 1))
    for i, (lb, ls, lt) in enumerate(lengths):
        k = kappa[:, i]
        phi = k * ls
        c, s = np.cos(phi), np.sin(phi)
        straight = k == 0.0
        ks = np.where(straight, 1.0, k)
        sk = np.where(straight, ls, s / ks)
        ck = np.where(straight, 0.0, 2.0 * np.sin(0.5 * phi) ** 2 / ks)
        ww = np.cross(tt, uu)
        nn = np.cos(theta[:, i])[:, None] * uu + np.sin(theta[:, i])[:, None] * ww
        t2 = c[:, None] * tt + s[:, None] * nn
        rr = rr + (lb + sk)[:, None] * tt + ck[:, None] * nn + lt * t2
        uu = c[:, None] * nn - s[:, None] * tt
        tt = t2
    return rr


LD = np.longdouble
HAVE_EXTENDED = np.finfo(LD).eps < 1e-18


def longdouble_tip(lengths, kappa, theta, r, t, n):
    """Same recursion in np.longdouble (80-bit on x86-64); reference for accuracy tests."""

    def cross(a, b):
        return np.array(
            [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
            dtype=LD,
        )

    rr = np.asarray(r, dtype=LD)
    tt = np.asarray(t, dtype=LD)
    tt = tt / np.sqrt(np.sum(tt * tt))
    uu = np.asarray(n, dtype=LD)
    uu = uu - np.sum(uu * tt) * tt
    uu = uu / np.sqrt(np.sum(uu * uu))
    for (lb, ls, lt), k, th in zip(lengths, kappa, theta, strict=True):
        lb, ls, lt, k, th = (LD(x) for x in (lb, ls, lt, k, th))
        phi = k * ls
        c, s = np.cos(phi), np.sin(phi)
        if k == 0:
            sk, ck = ls, LD(0)
        else:
            sk, ck = s / k, 2 * np.sin(phi / 2) ** 2 / k
        nn = np.cos(th) * uu + np.sin(th) * cross(tt, uu)
        t2 = c * tt + s * nn
        rr = rr + (lb + sk) * tt + ck * nn + lt * t2
        uu = c * nn - s * tt
        tt = t2
    return rr


def jacobian(lengths, kappa, theta, r=ORIGIN, t=EZ, n=EX):
    lengths = check_lengths(lengths)
    m = lengths.shape[0]
    tip = np.empty(3)
    jac = np.empty((3, 2 * m))
    tip_and_jacobian(
        lengths,
        np.ascontiguousarray(kappa, dtype=float),
        np.ascontiguousarray(theta, dtype=float),
        base_frame(r, t, n),
        tip,
        jac,
    )
    return tip, jac


# ---------------------------------------------------------------------------------------------
# 1. closed forms


@pytest.mark.parametrize("k", [1e-4, 0.01, 0.05, 0.1, 0.2, 1.0])
@pytest.mark.parametrize("L", [0.5, 7.0, 31.4])
@pytest.mark.parametrize("th", [0.0, 0.3, np.pi / 2, 2.5, np.pi, 4.0, 3 * np.pi / 2, 6.2])
def test_single_arc_closed_form(k, L, th):
    tip = fk([[0.0, L, 0.0]], [k], [th])[0]
    rho = 2.0 * math.sin(0.5 * k * L) ** 2 / k  # (1 - cos kL) / k
    expected = np.array([rho * math.cos(th), rho * math.sin(th), math.sin(k * L) / k])
    np.testing.assert_allclose(tip, expected, rtol=0, atol=1e-12 * max(1.0, L))


def test_theta_rotates_normal_toward_t_cross_n():
    # t_b = z, n_b = x: theta = pi/2 bends toward t_b x n_b = +y, never toward -y
    tip = fk([[0.0, 10.0, 0.0]], [0.1], [np.pi / 2])[0]
    assert tip[1] > 1.0
    assert abs(tip[0]) < 1e-12


def test_design_example_joint():
    lengths = [[4.0, 5.0 * np.pi, 36.0]]  # R = 10, quarter circle
    tip = fk(lengths, [0.1], [0.0])[0]
    np.testing.assert_allclose(tip, [46.0, 0.0, 14.0], rtol=0, atol=1e-12)
    cl = centerline(
        lengths=lengths,
        kappa=[0.1],
        theta=[0.0],
        base_position=ORIGIN,
        base_tangent=EZ,
        base_normal=EX,
    )
    np.testing.assert_allclose(cl.tip, [46.0, 0.0, 14.0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(cl.frames[-1, 1], EX, rtol=0, atol=1e-15)  # tangent +x
    np.testing.assert_allclose(cl.frames[-1, 2], -EZ, rtol=0, atol=1e-15)  # carried n~ = -z
    np.testing.assert_allclose(cl.frames[-1, 3], EY, rtol=0, atol=1e-15)  # t x n~ = +y


@pytest.mark.parametrize(
    ("theta2", "expected"),
    [(0.0, [20.0, 0.0, 0.0]), (np.pi / 2, [20.0, 10.0, 10.0]), (np.pi, [20.0, 0.0, 20.0])],
)
def test_second_joint_bends_relative_to_carried_normal(theta2, expected):
    # joint 1: quarter circle R = 10 from the origin along +z toward +x -> (10, 0, 10), t = +x,
    # carried n~_2 = -z, t x n~ = +y. Joint 2 (quarter circle R = 10) then bends toward
    # -z (theta2 = 0), +y (pi/2) or +z (pi).
    lengths = [[0.0, 5.0 * np.pi, 0.0], [0.0, 5.0 * np.pi, 0.0]]
    tip = fk(lengths, [0.1, 0.1], [0.0, theta2])[0]
    np.testing.assert_allclose(tip, expected, rtol=0, atol=1e-12)


def test_all_straight_exact_simple():
    lengths = [[1.0, 2.0, 3.0], [4.0, 0.0, 5.0], [6.0, 7.0, 8.0]]
    rng = np.random.default_rng(0)
    theta = rng.uniform(0, TWO_PI, (50, 3))
    tips = fk(lengths, np.zeros((50, 3)), theta, r=[1.0, -2.0, 3.0])
    np.testing.assert_array_equal(tips, np.tile([1.0, -2.0, 39.0], (50, 1)))


def test_all_straight_random_bases():
    rng = np.random.default_rng(1)
    for _ in range(50):
        m = int(rng.choice([1, 2, 3, 5]))
        lengths, _, theta = random_robot(rng, m)
        r, t, n = random_base(rng)
        t = t * rng.uniform(0.1, 10.0)  # unnormalised input is fine
        tip = fk(lengths, np.zeros(m), theta, r, t, n)[0]
        expected = r + lengths.sum() * unit(t)
        np.testing.assert_allclose(tip, expected, rtol=0, atol=1e-12 * max(1.0, np.abs(r).max()))


@pytest.mark.skipif(not HAVE_EXTENDED, reason="np.longdouble is not extended precision here")
def test_tiny_curvature_continuity():
    rng = np.random.default_rng(2)
    for _ in range(30):
        m = 3
        lengths, _, theta = random_robot(rng, m)
        lengths[:, 1] = rng.uniform(1.0, 40.0, m)
        r, t, n = random_base(rng)
        scale = lengths.sum()
        tip0 = fk(lengths, np.zeros(m), theta, r, t, n)[0]
        for k in (1e-300, 1e-15, 1e-12):
            kap = np.full(m, k)
            tip = fk(lengths, kap, theta, r, t, n)[0]
            ref = longdouble_tip(lengths, kap, theta, r, t, n).astype(float)
            np.testing.assert_allclose(tip, ref, rtol=0, atol=1e-12 * scale)
            # moving by O(k l^2): continuous at 0
            assert np.linalg.norm(tip - tip0) <= 10.0 * k * scale**2 + 1e-13 * scale


@pytest.mark.skipif(not HAVE_EXTENDED, reason="np.longdouble is not extended precision here")
@pytest.mark.parametrize(
    "f", [1 - 1e-2, 1 - 1e-6, 1 - 1e-12, 1 - 1e-15, 1.0, 1 + 1e-15, 1 + 1e-12, 1 + 1e-6, 1 + 1e-2]
)
def test_series_threshold_accuracy(f):
    """kappa_i l_s,i = f * SERIES_PHI on both sides of the Taylor switch, vs extended precision.

    Error relative to the robot's total length (see test_arc_bend_component_relative_accuracy
    for the component along the bending normal).
    """
    rng = np.random.default_rng(3)
    for _ in range(20):
        m = 3
        lengths, _, theta = random_robot(rng, m)
        lengths[:, 1] = rng.uniform(0.5, 40.0, m)
        r, t, n = random_base(rng)
        kap = f * SERIES_PHI / lengths[:, 1] * rng.choice([-1.0, 1.0], m)
        tip = fk(lengths, kap, theta, r, t, n)[0]
        ref = longdouble_tip(lengths, kap, theta, r, t, n).astype(float)
        np.testing.assert_allclose(tip, ref, rtol=0, atol=1e-12 * lengths.sum())


def test_series_threshold_no_jump():
    rng = np.random.default_rng(4)
    for _ in range(50):
        lengths, _, theta = random_robot(rng, 2)
        lengths[:, 1] = rng.uniform(0.5, 40.0, 2)
        k0 = SERIES_PHI / lengths[:, 1]
        lo = fk(lengths, k0 * (1 - 1e-13), theta)[0]
        hi = fk(lengths, k0 * (1 + 1e-13), theta)[0]
        assert np.linalg.norm(hi - lo) <= 1e-13 * lengths.sum()


@pytest.mark.skipif(not HAVE_EXTENDED, reason="np.longdouble is not extended precision here")
def test_arc_bend_component_relative_accuracy():
    """Single arc along z bending toward x: tip x = (1 - cos kL)/k, to 1e-12 relative."""
    ls = 30.0
    errs = []
    for f in (1 + 1e-12, 1 + 1e-9, 1 + 1e-6, 1.1, 1.5, 2.0, 3.0):
        k = f * SERIES_PHI / ls
        x = fk([[0.0, ls, 0.0]], [k], [0.0])[0, 0]
        ref = 2 * np.sin(LD(k) * LD(ls) / 2) ** 2 / LD(k)
        errs.append(float(abs((LD(x) - ref) / ref)))
    assert max(errs) <= 1e-12, errs


# ---------------------------------------------------------------------------------------------
# 2. independent formulations on random robots


def test_transform_chain_and_paper_recursion_agree_with_forward():
    rng = np.random.default_rng(5)
    for j in range(200):
        m = (1, 2, 3, 5)[j % 4]
        lengths, kappa, theta = random_robot(rng, m)
        r, t, n = random_base(rng)
        tip = fk(lengths, kappa, theta, r, t, n)[0]
        T = chain_pose(lengths, kappa, theta, r, t, n)
        np.testing.assert_allclose(tip, T[:3, 3], rtol=0, atol=1e-9)
        # the paper's literal equations (kappa > 0, away from 0 to avoid R - R cos cancellation)
        kpos = rng.uniform(0.005, 0.2, m)
        tip = fk(lengths, kpos, theta, r, t, n)[0]
        T = chain_pose(lengths, kpos, theta, r, t, n)
        rp, tp, ntp = paper_tip(lengths, kpos, theta, r, t, n)
        np.testing.assert_allclose(tip, rp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(T[:3, 3], rp, rtol=0, atol=1e-9)
        np.testing.assert_allclose(T[:3, 2], tp, rtol=0, atol=1e-12)  # tip tangent
        np.testing.assert_allclose(T[:3, 0], ntp, rtol=0, atol=1e-12)  # carried normal


def test_centerline_frames_match_transform_chain():
    for _, lengths, kappa, theta, (r, t, n), cl in random_centerlines(6):
        T = chain_pose(lengths, kappa, theta, r, t, n)
        np.testing.assert_allclose(cl.frames[-1, 0], T[:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(cl.frames[-1, 1], T[:3, 2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cl.frames[-1, 2], T[:3, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cl.frames[-1, 3], T[:3, 1], rtol=0, atol=1e-12)


def test_rotating_base_normal_equals_shifting_theta1():
    # n_b is free: rotating it by a about t_b is theta_1 + a
    rng = np.random.default_rng(7)
    for _ in range(50):
        lengths, kappa, theta = random_robot(rng, 3)
        r, t, n = random_base(rng)
        a = rng.uniform(0, TWO_PI)
        n_rot = math.cos(a) * n + math.sin(a) * np.cross(t, n)
        th2 = theta.copy()
        th2[0] += a
        np.testing.assert_allclose(
            fk(lengths, kappa, theta, r, t, n_rot),
            fk(lengths, kappa, th2, r, t, n),
            rtol=0,
            atol=1e-10,
        )


# ---------------------------------------------------------------------------------------------
# 3. kernel vs vectorised numpy, batch vs single


@pytest.mark.parametrize("m", [3, 5])
def test_kernel_matches_numpy_reference(m):
    rng = np.random.default_rng(10 + m)
    N = 10_000
    lengths, _, _ = random_robot(rng, m)
    r, t, n = random_base(rng)
    kappa = rng.uniform(-0.2, 0.2, (N, m))
    kappa[rng.random((N, m)) < 0.1] = 0.0
    near = rng.random((N, m)) < 0.05  # around the series switch
    ls_safe = np.where(lengths[:, 1] > 0, lengths[:, 1], 1.0)
    kappa[near] = (SERIES_PHI / ls_safe * rng.uniform(0.5, 1.5, (N, m)))[near]
    theta = rng.uniform(0, TWO_PI, (N, m))
    tips = fk(lengths, kappa, theta, r, t, n)
    assert tips.shape == (N, 3)
    ref = numpy_tips(lengths, kappa, theta, r, t, n)
    np.testing.assert_allclose(tips, ref, rtol=0, atol=1e-10)

    # batch == one configuration at a time == any other slicing (block boundaries), bitwise
    single = np.vstack([fk(lengths, kappa[q], theta[q], r, t, n) for q in range(600)])
    np.testing.assert_array_equal(tips[:600], single)
    for lo in (1, 37, 255, 256, 257):
        np.testing.assert_array_equal(tips[lo:], fk(lengths, kappa[lo:], theta[lo:], r, t, n))


def test_forward_empty_batch():
    out = fk([[1.0, 2.0, 3.0]], np.zeros((0, 1)), np.zeros((0, 1)))
    assert out.shape == (0, 3)


# ---------------------------------------------------------------------------------------------
# 4. sincos


@njit
def _sincos_array(x):
    s = np.empty_like(x)
    c = np.empty_like(x)
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])
    return s, c


def test_sincos_matches_numpy():
    x = np.concatenate(
        [
            np.linspace(-50.0, 50.0, 1_000_001),
            np.arange(-63, 64) * (np.pi / 4),
            np.arange(-31, 32) * (np.pi / 2),
            [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-8, -1e-8, 50.0, -50.0],
        ]
    )
    s, c = _sincos_array(x)
    np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=1e-15)
    np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=1e-15)
    s0, c0 = sincos(0.0)
    assert s0 == 0.0
    assert c0 == 1.0  # exact: the straight limit relies on it


# ---------------------------------------------------------------------------------------------
# 5. Jacobian


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(20)
    h = 1e-6
    for j in range(60):
        m = (1, 2, 3, 5)[j % 4]
        lengths, _, theta = random_robot(rng, m)
        r, t, n = random_base(rng)
        kappa = rng.uniform(-0.2, 0.2, m)
        kappa[rng.random(m) < 0.3] = 0.0
        if j % 5 == 0 and lengths[0, 1] > 0:
            kappa[0] = SERIES_PHI / lengths[0, 1] * rng.choice([0.99, 1.01, -0.99, -1.01])
        tip, jac = jacobian(lengths, kappa, theta, r, t, n)
        np.testing.assert_allclose(tip, fk(lengths, kappa, theta, r, t, n)[0], rtol=0, atol=1e-12)
        fd = np.empty_like(jac)
        for i in range(m):
            for col, vec in ((2 * i, kappa), (2 * i + 1, theta)):
                plus, minus = vec.copy(), vec.copy()
                plus[i] += h
                minus[i] -= h
                if vec is kappa:
                    a = fk(lengths, plus, theta, r, t, n)[0]
                    b = fk(lengths, minus, theta, r, t, n)[0]
                else:
                    a = fk(lengths, kappa, plus, r, t, n)[0]
                    b = fk(lengths, kappa, minus, r, t, n)[0]
                fd[:, col] = (a - b) / (2 * h)
        scale = max(1.0, np.abs(jac).max())
        np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6 * scale)


# ---------------------------------------------------------------------------------------------
# 6. canonical


def test_canonical_same_tip():
    rng = np.random.default_rng(30)
    for m in (1, 2, 3, 5):
        lengths, _, _ = random_robot(rng, m)
        r, t, n = random_base(rng)
        kappa = rng.uniform(-0.2, 0.2, (500, m))
        kappa[rng.random((500, m)) < 0.1] = 0.0
        theta = rng.uniform(-3 * TWO_PI, 3 * TWO_PI, (500, m))
        k2, th2 = canonical(kappa, theta)
        assert k2.shape == kappa.shape
        assert th2.shape == theta.shape
        assert np.all(k2 >= 0)
        np.testing.assert_array_equal(k2, np.abs(kappa))
        assert np.all((th2 >= 0) & (th2 < TWO_PI))
        np.testing.assert_allclose(
            fk(lengths, k2, th2, r, t, n), fk(lengths, kappa, theta, r, t, n), rtol=0, atol=1e-9
        )
        # one configuration (1-D) keeps its shape
        k1, th1 = canonical(kappa[0], theta[0])
        assert k1.shape == (m,)
        np.testing.assert_array_equal(k1, k2[0])
        np.testing.assert_array_equal(th1, th2[0])
    # inputs are not modified
    kap = np.array([-0.1, 0.1])
    th = np.array([0.5, 0.5])
    canonical(kap, th)
    np.testing.assert_array_equal(kap, [-0.1, 0.1])
    np.testing.assert_array_equal(th, [0.5, 0.5])


def test_canonical_theta_strictly_below_two_pi():
    _, th = canonical(np.array([0.1, -0.1]), np.array([-1e-17, np.pi - 1e-16]))
    assert np.all(th < TWO_PI), th


# ---------------------------------------------------------------------------------------------
# 7. centerline


def test_centerline_tip_and_frames():
    for m, lengths, kappa, theta, (r, t, n), cl in random_centerlines(40):
        np.testing.assert_allclose(cl.tip, fk(lengths, kappa, theta, r, t, n)[0], atol=1e-9)
        np.testing.assert_array_equal(cl.points[0], r)
        assert cl.joint_start.shape == (m + 1,)
        assert cl.joint_start[0] == 0
        assert cl.joint_start[-1] == len(cl.points)
        assert cl.frames.shape == (m + 1, 4, 3)
        for i, fr in enumerate(cl.frames):
            R = fr[1:]  # rows t, n~, w
            np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.cross(fr[1], fr[2]), fr[3], rtol=0, atol=1e-12)
            if i < m:
                np.testing.assert_array_equal(cl.points[cl.joint_start[i]], fr[0])
        # chord lengths along each arc are equal (constant curvature)
        for i in range(m):
            pts = cl.points[cl.joint_start[i] + 1 : cl.joint_start[i + 1] - 1]
            chords = np.linalg.norm(np.diff(pts, axis=0), axis=1)
            np.testing.assert_allclose(chords, chords[0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("spa", [1, 4, 16])
def test_centerline_straight_spacing(spa):
    lengths = np.array([[2.0, 8.0, 1.0], [0.0, 4.0, 3.0], [5.0, 0.0, 0.0]])
    rng = np.random.default_rng(41)
    r, t, n = random_base(rng)
    cl = centerline(
        lengths=lengths,
        kappa=np.zeros(3),
        theta=rng.uniform(0, TWO_PI, 3),
        base_position=r,
        base_tangent=t,
        base_normal=n,
        samples_per_arc=spa,
    )
    # per joint: base point, end of base, spa points along the spine, end of top
    assert len(cl.points) == 3 * (spa + 3)
    np.testing.assert_array_equal(cl.joint_start, np.arange(4) * (spa + 3))
    steps = np.diff(cl.points, axis=0)
    expected = []
    for i, (lb, ls, lt) in enumerate(lengths):
        if i:
            expected.append(0.0)  # the joint's base point repeats the previous joint's tip
        expected += [lb, *([ls / spa] * spa), lt]
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), expected, rtol=0, atol=1e-12)
    # all along t_b
    s = cl.points - r
    np.testing.assert_allclose(np.cross(s, unit(t)), 0.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s @ unit(t), np.cumsum([0.0, *expected]), rtol=0, atol=1e-12)


def test_centerline_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="for one configuration"):
        centerline(
            lengths=[[1.0, 2.0, 3.0]] * 2,
            kappa=[0.1],
            theta=[0.0, 0.0],
            base_position=ORIGIN,
            base_tangent=EZ,
            base_normal=EX,
        )


# ---------------------------------------------------------------------------------------------
# 8. validation


def _call(**over):
    kw = {
        "lengths": [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]],
        "kappa": np.zeros((4, 2)),
        "theta": np.zeros((4, 2)),
        "base_position": ORIGIN,
        "base_tangent": EZ,
        "base_normal": EX,
    }
    kw.update(over)
    return forward(**kw)


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"base_tangent": [0.0, 0.0, 0.0]}, "base_tangent must be non-zero"),
        ({"base_normal": [0.0, 0.0, 0.0]}, "base_normal must be non-zero"),
        ({"base_position": [0.0, np.nan, 0.0]}, "base_position must be finite"),
        ({"base_position": [np.inf, 0.0, 0.0]}, "base_position must be finite"),
        ({"base_tangent": [0.0, 0.0, np.nan]}, "base_tangent must be finite"),
        ({"base_tangent": [0.0, -np.inf, 1.0]}, "base_tangent must be finite"),
        ({"base_normal": [np.nan, 0.0, 0.0]}, "base_normal must be finite"),
        ({"base_normal": [np.inf, 0.0, 0.0]}, "base_normal must be finite"),
        ({"base_normal": [0.0, 0.0, -3.0]}, "must not be parallel"),
        ({"base_normal": [1e-12, 0.0, 1.0]}, "must not be parallel"),
        ({"base_tangent": [0.0, 1.0]}, "base_tangent must be a 3-vector"),
        ({"base_position": np.zeros((3, 1))}, "base_position must be a 3-vector"),
        ({"lengths": [1.0, 2.0, 3.0]}, r"lengths must have shape \(m, 3\)"),
        ({"lengths": [[1.0, 2.0], [3.0, 4.0]]}, r"lengths must have shape \(m, 3\)"),
        ({"lengths": np.zeros((0, 3))}, r"lengths must have shape \(m, 3\)"),
        ({"lengths": [[1.0, -2.0, 3.0], [4.0, 5.0, 6.0]]}, "finite and non-negative"),
        ({"lengths": [[1.0, 2.0, 3.0], [4.0, 5.0, np.nan]]}, "finite and non-negative"),
        ({"lengths": [[1.0, 2.0, 3.0], [np.inf, 5.0, 6.0]]}, "finite and non-negative"),
        ({"kappa": np.zeros((4, 3)), "theta": np.zeros((4, 3))}, r"kappa must have shape \(N, 2\)"),
        ({"kappa": np.zeros(2), "theta": np.zeros(2)}, r"kappa must have shape \(N, 2\)"),
        ({"theta": np.zeros((3, 2))}, "like kappa"),
        ({"theta": np.zeros((4, 1))}, "like kappa"),
    ],
)
def test_forward_validation(over, match):
    with pytest.raises(ValueError, match=match):
        _call(**over)


def test_check_lengths_returns_contiguous_float():
    arr = check_lengths(np.asfortranarray(np.array([[1, 2, 3], [4, 5, 6]])))
    assert arr.dtype == np.float64
    assert arr.flags.c_contiguous
    np.testing.assert_array_equal(arr, [[1, 2, 3], [4, 5, 6]])


# ---------------------------------------------------------------------------------------------
# 9. Gram-Schmidt of the base normal


def test_base_frame_orthonormal():
    rng = np.random.default_rng(50)
    for _ in range(50):
        t = rng.standard_normal(3) * rng.uniform(0.1, 10)
        n = rng.standard_normal(3) * rng.uniform(0.1, 10)
        f = base_frame(rng.standard_normal(3), t, n)
        assert f.shape == (4, 3)
        R = f[1:]
        np.testing.assert_allclose(R @ R.T, np.eye(3), rtol=0, atol=1e-14)
        np.testing.assert_allclose(f[1], unit(t), rtol=0, atol=1e-15)
        np.testing.assert_allclose(np.cross(f[1], f[2]), f[3], rtol=0, atol=1e-15)
        assert np.dot(f[2], n) > 0  # same side as the given normal


def test_non_orthogonal_normal_is_gram_schmidted():
    rng = np.random.default_rng(51)
    for _ in range(50):
        m = int(rng.choice([1, 2, 3, 5]))
        lengths, _, _ = random_robot(rng, m)
        kappa = rng.uniform(0, 0.2, (20, m))
        theta = rng.uniform(0, TWO_PI, (20, m))
        r, t, n = random_base(rng)
        skewed = rng.uniform(0.2, 5.0) * n + rng.uniform(-3.0, 3.0) * t
        np.testing.assert_allclose(
            fk(lengths, kappa, theta, r, t, skewed),
            fk(lengths, kappa, theta, r, t, n),
            rtol=0,
            atol=1e-10,
        )
        np.testing.assert_allclose(
            base_frame(r, t, skewed), base_frame(r, t, n), rtol=0, atol=1e-14
        )
