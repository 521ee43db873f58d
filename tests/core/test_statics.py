"""Tests of core.torque.statics: joint centroids, gravity torques at joint bases and their
Jacobian."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers import joint_torques, torque_jacobian

from core.kinematics import fk as kinematics
from core.torque import statics

G = 9.81
SPOT_LENGTHS = np.array([[20.0, 30.0, 0.0], [15.0, 25.0, 0.0], [10.0, 25.0, 50.0]])
SPOT_FRAME = kinematics.base_frame((75, 45, -70), (-1, 0, 0), (0, 0, 1))
X_FRAME = kinematics.base_frame((0, 0, 0), (1, 0, 0), (0, 0, 1))


def reference_statics(lengths, kappa, theta, frame0, payload, masses, gravity):
    """Plain numpy: centroids (m, 3) by Gauss-Legendre quadrature of the centre line, tip (3,)
    and torques (m, 3) by summing (r_mass - r_b,i) x (mass g) over the distal masses."""
    nodes, weights = np.polynomial.legendre.leggauss(24)
    r, t, u = frame0[0].copy(), frame0[1].copy(), frame0[2].copy()
    w = np.cross(t, u)
    bases, cents = [], []
    for (lb, ls, lt), k, th in zip(lengths, kappa, theta, strict=True):
        n = math.cos(th) * u + math.sin(th) * w
        b = np.cross(t, n)
        bases.append(r.copy())
        a = r + lb * t

        def arc(s, k=k, a=a, t=t, n=n):
            if k == 0.0:
                return a + s * t
            return a + math.sin(k * s) / k * t + 2 * math.sin(k * s / 2) ** 2 / k * n

        s_nodes = 0.5 * ls * (nodes + 1.0)
        arc_c = sum(wq * arc(sq) for wq, sq in zip(weights, s_nodes, strict=True)) / 2.0
        e = arc(ls)
        phi = k * ls
        t2 = math.cos(phi) * t + math.sin(phi) * n
        r2 = e + lt * t2
        total = lb + ls + lt
        if total > 0:
            cents.append((lb * (r + a) / 2 + ls * arc_c + lt * (e + r2) / 2) / total)
        else:
            cents.append(r.copy())
        u = math.cos(phi) * n - math.sin(phi) * t
        t, w, r = t2, b, r2
    tip = r
    g = np.asarray(gravity, dtype=float)
    taus = []
    for i, rb in enumerate(bases):
        tau = np.cross((tip - rb) * 0.01, payload * g)
        for j in range(i, len(bases)):
            tau = tau + np.cross((cents[j] - rb) * 0.01, masses[j] * g)
        taus.append(tau)
    return np.array(cents), tip, np.array(taus)


def test_straight_horizontal_single_joint_by_hand():
    a, b, c = 4.0, 10.0, 6.0
    mp, mj = 2.0, 3.0
    total = a + b + c
    tau = joint_torques([[a, b, c]], [0.0], [0.3], X_FRAME, payload=mp, joint_masses=mj)
    # r x F with r along +x (m) and F = (0, 0, -9.81 m): (0, +9.81 m |r|, 0)
    expected = np.array([[0.0, G * (mp * total + mj * total / 2) / 100, 0.0]])
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)
    cen = statics.joint_centroids([[a, b, c]], [0.0], [0.3], X_FRAME)
    np.testing.assert_allclose(cen, [[total / 2, 0, 0]], atol=1e-12)


def test_straight_three_joints_by_hand():
    lengths = np.array([[2.0, 3.0, 1.0], [4.0, 5.0, 0.0], [1.0, 2.0, 3.0]])
    masses = np.array([1.0, 2.0, 3.0])
    mp = 0.5
    bases = np.array([0.0, 6.0, 15.0])
    cents = np.array([3.0, 10.5, 18.0])
    tip = 21.0
    tau = joint_torques(
        lengths, np.zeros(3), [0.1, 2.0, 4.0], X_FRAME, payload=mp, joint_masses=masses
    )
    expected = np.zeros((3, 3))
    for i in range(3):
        arm = mp * (tip - bases[i]) + sum(masses[j] * (cents[j] - bases[i]) for j in range(i, 3))
        expected[i, 1] = G * arm / 100
    # by hand: joint 1: 0.5*21 + 3 + 21 + 54 = 88.5 kg cm
    assert expected[0, 1] == pytest.approx(G * 88.5 / 100, rel=1e-14)
    np.testing.assert_allclose(tau, expected, rtol=1e-12, atol=1e-12)


def test_half_circle_arc_centroid():
    radius = 10.0
    ls = math.pi * radius
    cen = statics.joint_centroids([[0.0, ls, 0.0]], [1.0 / radius], [0.0], X_FRAME)
    # the arc's circle is centred at R n = (0, 0, R); its centroid lies 2R/pi from that centre
    # towards t (the tangent at the arc's start)
    np.testing.assert_allclose(cen, [[2 * radius / math.pi, 0.0, radius]], rtol=1e-12, atol=1e-12)
    # negative curvature bends towards -n: mirrored
    cen = statics.joint_centroids([[0.0, ls, 0.0]], [-1.0 / radius], [0.0], X_FRAME)
    np.testing.assert_allclose(cen, [[2 * radius / math.pi, 0.0, -radius]], atol=1e-12)


def test_zero_length_joint_centroid_at_base():
    lengths = [[3.0, 4.0, 5.0], [0.0, 0.0, 0.0]]
    cen = statics.joint_centroids(lengths, [0.05, 0.1], [0.2, 0.3], X_FRAME)
    tip = kinematics.forward(
        lengths=lengths,
        kappa=[[0.05, 0.1]],
        theta=[[0.2, 0.3]],
        base_position=(0, 0, 0),
        base_tangent=(1, 0, 0),
        base_normal=(0, 0, 1),
    )[0]
    np.testing.assert_allclose(cen[1], tip, atol=1e-12)


@pytest.mark.parametrize("kappa", [1e-9, 1e-6, 0.05 / 25.0, 0.02, 0.1])
def test_centroids_and_torques_match_numpy_reference(kappa):
    rng = np.random.default_rng(int(kappa * 1e9) % 1000)
    for _ in range(5):
        k = kappa * rng.choice([-1.0, 1.0], 3) * rng.uniform(0.5, 1.0, 3)
        if kappa == 0.05 / 25.0:
            k = np.array([0.05 / 30.0, 0.05 / 25.0, 0.05 / 25.0 * (1 + 1e-12)])  # series edge
        th = rng.uniform(0, 2 * np.pi, 3)
        masses = rng.uniform(0.2, 2.0, 3)
        g = rng.normal(size=3) * 5
        cen_ref, tip_ref, tau_ref = reference_statics(
            SPOT_LENGTHS, k, th, SPOT_FRAME, 1.3, masses, g
        )
        cen = statics.joint_centroids(SPOT_LENGTHS, k, th, SPOT_FRAME)
        tip, tau = statics.tip_and_torques(SPOT_LENGTHS, k, th, SPOT_FRAME, 1.3, masses, g)
        np.testing.assert_allclose(cen, cen_ref, atol=1e-9)
        np.testing.assert_allclose(tip, tip_ref, atol=1e-9)
        np.testing.assert_allclose(tau, tau_ref, rtol=1e-9, atol=1e-9)


def test_full_joint_centroid_against_dense_centerline():
    lengths = np.array([[4.0, 5 * np.pi, 36.0]])
    cen = statics.joint_centroids(
        lengths, [0.1], [0.0], kinematics.base_frame((0, 0, 0), (0, 0, 1), (1, 0, 0))
    )
    cl = kinematics.centerline(
        lengths=lengths,
        kappa=[0.1],
        theta=[0.0],
        base_position=(0, 0, 0),
        base_tangent=(0, 0, 1),
        base_normal=(1, 0, 0),
        samples_per_arc=4000,
    )
    seg = np.linalg.norm(np.diff(cl.points, axis=0), axis=1)
    mid = 0.5 * (cl.points[1:] + cl.points[:-1])
    dense = (seg[:, None] * mid).sum(0) / seg.sum()
    np.testing.assert_allclose(cen[0], dense, atol=1e-6)


def test_straight_limit_continuity():
    k0 = np.zeros(3)
    k1 = np.full(3, 1e-9)
    th = np.array([0.3, 1.2, 5.0])
    for fn in (statics.joint_centroids, joint_torques):
        a = fn(SPOT_LENGTHS, k0, th, SPOT_FRAME)
        b = fn(SPOT_LENGTHS, k1, th, SPOT_FRAME)
        assert np.all(np.isfinite(a))
        np.testing.assert_allclose(a, b, atol=1e-6)
    # across the series threshold phi = 0.05 the terms are continuous
    f_lo = statics.arc_centroid_terms(0.05 * (1 - 1e-13))
    f_hi = statics.arc_centroid_terms(0.05 * (1 + 1e-13))
    np.testing.assert_allclose(f_lo, f_hi, rtol=1e-11)
    d_lo = statics.arc_end_derivs(0.05 * (1 - 1e-13), 7.0)
    d_hi = statics.arc_end_derivs(0.05 * (1 + 1e-13), 7.0)
    np.testing.assert_allclose(d_lo, d_hi, rtol=1e-11)


def test_batched_equals_loop():
    rng = np.random.default_rng(3)
    k = rng.uniform(-0.12, 0.12, (50, 3))
    th = rng.uniform(0, 2 * np.pi, (50, 3))
    tips, taus = statics.tip_and_torques(SPOT_LENGTHS, k, th, SPOT_FRAME, 0.7, [1.0, 2.0, 0.5])
    cens = statics.joint_centroids(SPOT_LENGTHS, k, th, SPOT_FRAME)
    assert tips.shape == (50, 3) and taus.shape == (50, 3, 3) and cens.shape == (50, 3, 3)
    fk = kinematics.forward_from(SPOT_LENGTHS, k, th, SPOT_FRAME)
    np.testing.assert_allclose(tips, fk, atol=1e-10)
    for q in range(50):
        tip1, tau1 = statics.tip_and_torques(
            SPOT_LENGTHS, k[q], th[q], SPOT_FRAME, 0.7, [1.0, 2.0, 0.5]
        )
        np.testing.assert_array_equal(tau1, taus[q])
        np.testing.assert_array_equal(tip1, tips[q])
        np.testing.assert_array_equal(
            statics.joint_centroids(SPOT_LENGTHS, k[q], th[q], SPOT_FRAME), cens[q]
        )


@pytest.mark.parametrize("scale", [0.0, 1e-4, 0.01, 0.12])
def test_torque_jacobian_matches_finite_differences(scale):
    rng = np.random.default_rng(7)
    masses = np.array([1.0, 0.5, 2.0])
    g = np.array([0.5, -1.0, -9.81])
    for _ in range(4):
        k = rng.uniform(-1, 1, 3) * scale
        th = rng.uniform(0, 2 * np.pi, 3)
        tip, jac, tau, jtau = torque_jacobian(SPOT_LENGTHS, k, th, SPOT_FRAME, 1.5, masses, g)
        tip_k = np.empty(3)
        jac_k = np.empty((3, 6))
        kinematics.tip_and_jacobian(SPOT_LENGTHS, k, th, SPOT_FRAME, tip_k, jac_k)
        np.testing.assert_allclose(tip, tip_k, atol=1e-11)
        np.testing.assert_allclose(jac, jac_k, atol=1e-7)
        q0 = np.empty(6)
        q0[0::2], q0[1::2] = k, th
        fd = np.empty((9, 6))
        fd_tip = np.empty((3, 6))
        for j in range(6):
            step = 1e-6 if j % 2 == 0 else 1e-5
            qp, qm = q0.copy(), q0.copy()
            qp[j] += step
            qm[j] -= step
            tp, taup = statics.tip_and_torques(
                SPOT_LENGTHS, qp[0::2], qp[1::2], SPOT_FRAME, 1.5, masses, g
            )
            tm, taum = statics.tip_and_torques(
                SPOT_LENGTHS, qm[0::2], qm[1::2], SPOT_FRAME, 1.5, masses, g
            )
            fd[:, j] = (taup - taum).ravel() / (2 * step)
            fd_tip[:, j] = (tp - tm) / (2 * step)
        np.testing.assert_allclose(jtau, fd, rtol=1e-6, atol=1e-6 * np.abs(jtau).max())
        np.testing.assert_allclose(jac, fd_tip, rtol=1e-6, atol=1e-6 * np.abs(jac).max())
        np.testing.assert_allclose(
            tau, joint_torques(SPOT_LENGTHS, k, th, SPOT_FRAME, 1.5, masses, g), atol=1e-13
        )


def test_kernel_returns_half_square_and_objective():
    rng = np.random.default_rng(11)
    k = rng.uniform(-0.1, 0.1, 3)
    th = rng.uniform(0, 6, 3)
    tip = np.empty(3)
    tau = np.empty((3, 3))
    h = statics.tip_torques_kernel(
        SPOT_LENGTHS,
        k,
        th,
        SPOT_FRAME,
        np.ones(3),
        1.0,
        np.array(statics.DEFAULT_GRAVITY),
        statics.scratch(3),
        tip,
        tau,
    )
    half_sq, cost = statics.torque_objective(tau)
    assert h == pytest.approx(0.5 * np.sum(tau**2), rel=1e-14)
    assert half_sq == pytest.approx(h, rel=1e-14)
    assert cost == pytest.approx(np.linalg.norm(tau, axis=1).sum(), rel=1e-14)
    hs, cs = statics.torque_objective(np.stack([tau, 2 * tau]))
    np.testing.assert_allclose(hs, [h, 4 * h], rtol=1e-14)
    np.testing.assert_allclose(cs, [cost, 2 * cost], rtol=1e-14)
    # torques are perpendicular to gravity
    np.testing.assert_allclose(tau @ np.array(statics.DEFAULT_GRAVITY), 0.0, atol=1e-12)


def test_shape_checks():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        joint_torques(SPOT_LENGTHS, np.zeros((4, 2)), np.zeros((4, 2)), SPOT_FRAME)
    with pytest.raises(ValueError, match="theta must have shape"):
        joint_torques(SPOT_LENGTHS, np.zeros((4, 3)), np.zeros((5, 3)), SPOT_FRAME)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        joint_torques(SPOT_LENGTHS, np.zeros(3), np.zeros(3), SPOT_FRAME, joint_masses=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        statics.joint_centroids(SPOT_LENGTHS, np.zeros(3), np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="gravity"):
        joint_torques(SPOT_LENGTHS, np.zeros(3), np.zeros(3), SPOT_FRAME, gravity=(0, -9.81))
    with pytest.raises(ValueError, match="payload"):
        joint_torques(SPOT_LENGTHS, np.zeros(3), np.zeros(3), SPOT_FRAME, payload=-1)
    with pytest.raises(ValueError, match=r"\(m, 3\)"):
        joint_torques([[1.0, 2.0]], np.zeros(1), np.zeros(1), SPOT_FRAME)
    with pytest.raises(ValueError, match=r"\(\.\.\., m, 3\)"):
        statics.torque_objective(np.zeros(3))


def test_kernels_refuse_arrays_that_disagree():
    k3, f0, m1, g = np.zeros(3), SPOT_FRAME, np.ones(3), np.array([0.0, 0.0, -9.81])
    ws, tip, tau = statics.scratch(3), np.empty(3), np.empty((3, 3))
    with pytest.raises(ValueError, match="disagree"):
        statics.tip_torques_kernel(SPOT_LENGTHS, np.zeros(2), k3, f0, m1, 1.0, g, ws, tip, tau)
    with pytest.raises(ValueError, match="ws must"):
        statics.tip_torques_kernel(
            SPOT_LENGTHS, k3, k3, f0, m1, 1.0, g, statics.scratch(2), tip, tau
        )
    with pytest.raises(ValueError, match="jac must"):
        statics.tip_jac_kernel(SPOT_LENGTHS, k3, k3, f0, ws, tip, np.empty((3, 4)))
    with pytest.raises(ValueError, match="jtau must"):
        statics.tip_torques_jac_kernel(SPOT_LENGTHS, k3, k3, f0, m1, 1.0, g, ws, tip,
                                       np.empty((3, 6)), tau, np.empty((6, 6)))  # fmt: skip
    k5 = np.zeros((5, 3))
    with pytest.raises(ValueError, match="disagree"):
        statics.torques_batch_kernel(SPOT_LENGTHS, k5, k5, f0, m1, 1.0, g, np.empty((4, 3)),
                                     np.empty((5, 3, 3)))  # fmt: skip
    with pytest.raises(ValueError, match="disagree"):
        statics.centroids_kernel(SPOT_LENGTHS, k5, k5, f0, np.empty((5, 2, 3)))
