"""Tests of core.torque.solve: torque-minimising IK, fast solver against scipy's trust-constr."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
from helpers import joint_torques, torque_jacobian
from scipy.linalg import null_space

from core.ik import IKSolution
from core.kinematics import fk as kinematics
from core.torque import reference as torque_reference
from core.torque import solve as torque_ik
from core.torque import statics

SPOT_LENGTHS = np.array([[20.0, 30.0, 0.0], [15.0, 25.0, 0.0], [10.0, 25.0, 50.0]])
SPOT_RMIN = np.array([10.22, 8.3, 8.3])
SPOT_FRAME = kinematics.base_frame((75, 45, -70), (-1, 0, 0), (0, 0, 1))
SPOT_CORNERS = np.array(
    [(37.7, 10.9, 0.0), (37.7, 70.3, 0.0), (13.7, 70.3, -120.8), (13.7, 10.9, -120.8)]
)


def polygon_targets(corners: np.ndarray, n: int) -> np.ndarray:
    """n points evenly spaced by arc length around the closed polygon, from the first corner."""
    edges = np.roll(corners, -1, axis=0) - corners
    lens = np.linalg.norm(edges, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(lens)])
    out = []
    for s in np.arange(n) * cum[-1] / n:
        i = int(np.searchsorted(cum, s, side="right") - 1)
        out.append(corners[i] + (s - cum[i]) / lens[i] * edges[i])
    return np.array(out)


SPOT_TARGETS = polygon_targets(SPOT_CORNERS, 32)


def half_sq(lengths, kappa, theta, frame0=SPOT_FRAME):
    tau = joint_torques(lengths, kappa, theta, frame0)
    return float(statics.torque_objective(tau)[0])


def tip_jac(lengths, q, frame0=SPOT_FRAME):
    n = q.size
    tip = np.empty(3)
    jac = np.empty((3, n))
    kinematics.tip_and_jacobian(
        lengths, np.ascontiguousarray(q[0::2]), np.ascontiguousarray(q[1::2]), frame0, tip, jac
    )
    return tip, jac


def project(lengths, q, target, free, frame0=SPOT_FRAME):
    """Min-norm Newton projection of q onto tip(q) = target over the free variables."""
    q = q.copy()
    for _ in range(60):
        tip, jac = tip_jac(lengths, q, frame0)
        c = tip - target
        if np.linalg.norm(c) < 1e-11:
            return q
        q[free] -= np.linalg.lstsq(jac[:, free], c, rcond=None)[0]
    return None


@pytest.fixture(scope="module")
def fast_spot():
    # warm the JIT on one point so the timing below is the solver's own
    torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS[:1])
    t0 = time.perf_counter()
    res = torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS)
    res.seconds = time.perf_counter() - t0
    return res


def test_spot_welding_fast_reaches_every_target(fast_spot):
    res = fast_spot
    assert res.kappa.shape == (32, 3) and res.theta.shape == (32, 3)
    assert res.success.all() and res.feasible
    tips = kinematics.forward(
        lengths=SPOT_LENGTHS,
        kappa=res.kappa,
        theta=res.theta,
        base_position=SPOT_FRAME[0],
        base_tangent=SPOT_FRAME[1],
        base_normal=SPOT_FRAME[2],
    )
    assert np.linalg.norm(tips - SPOT_TARGETS, axis=1).max() < 1e-4
    assert res.residual.max() < 1e-6
    # canonical and within the curvature bounds
    assert np.all(res.kappa >= 0) and np.all(res.kappa <= 1 / SPOT_RMIN * (1 + 1e-12))
    assert np.all(res.theta >= 0) and np.all(res.theta < 2 * np.pi)
    tau = joint_torques(SPOT_LENGTHS, res.kappa, res.theta, SPOT_FRAME)
    hs, cost = statics.torque_objective(tau)
    np.testing.assert_allclose(res.cost, cost, rtol=1e-12)
    np.testing.assert_allclose(res.half_sq, hs, rtol=1e-12)
    assert res.total_cost == pytest.approx(cost.sum(), rel=1e-12)
    # a 1 kg payload 40-90 cm from the base under 9.81 m/s^2 alone gives 4-9 N m at joint 1
    assert np.all(res.cost > 10) and np.all(res.cost < 40)
    d = res.to_dict()
    assert len(d["cost"]) == 32 and d["feasible"] is True
    assert isinstance(res, IKSolution)  # its fields and their lists as the position IK's
    assert d["kappa"] == res.kappa.tolist() and d["iterations"] == res.iterations.tolist()
    assert d["total_cost"] == res.total_cost and d["seconds"] == res.seconds


def test_spot_welding_solutions_are_constrained_local_minima(fast_spot):
    res = fast_spot
    kmax = 1 / SPOT_RMIN
    rng = np.random.default_rng(5)
    for p in range(0, 32, 3):
        q = np.empty(6)
        q[0::2], q[1::2] = res.kappa[p], res.theta[p]
        h0 = half_sq(SPOT_LENGTHS, q[0::2], q[1::2])
        at_bound = np.zeros(6, dtype=bool)
        at_bound[0::2] = res.kappa[p] >= kmax * (1 - 1e-9)
        free = np.flatnonzero(~at_bound)
        _, jac = tip_jac(SPOT_LENGTHS, q)
        _, _, tau, jtau = torque_jacobian(SPOT_LENGTHS, q[0::2], q[1::2], SPOT_FRAME)
        grad = jtau.T @ tau.ravel()
        z = null_space(jac[:, free])
        # first order: the gradient has no component along the manifold's free directions
        assert np.linalg.norm(z.T @ grad[free]) <= 1e-5 * np.linalg.norm(grad)
        # active bounds: moving inwards must not lower h (the multiplier's sign)
        lam = np.linalg.lstsq(jac[:, free].T, -grad[free], rcond=None)[0]
        gl = grad + jac.T @ lam
        assert np.all(gl[at_bound] <= 1e-6 * np.linalg.norm(grad))
        # second order: feasible perturbations along the manifold do not decrease h
        scale = np.where(np.arange(6) % 2 == 0, 1 / SPOT_LENGTHS[np.arange(6) // 2, 1], 1.0)
        dirs = [z[:, j] for j in range(z.shape[1])] + [
            z @ rng.normal(size=z.shape[1]) for _ in range(4)
        ]
        for d in dirs:
            d = d / np.linalg.norm(d)
            for step in (1e-3, 1e-2, 5e-2):
                for sign in (1.0, -1.0):
                    qt = q.copy()
                    qt[free] += sign * step * d * scale[free]
                    qt = project(SPOT_LENGTHS, qt, SPOT_TARGETS[p], free)
                    if qt is None or np.any(np.abs(qt[0::2]) > kmax):
                        continue
                    assert half_sq(SPOT_LENGTHS, qt[0::2], qt[1::2]) >= h0 * (1 - 1e-9)
        for i in np.flatnonzero(at_bound[0::2]):
            qt = q.copy()
            qt[2 * i] -= 1e-3 * kmax[i]
            qt = project(SPOT_LENGTHS, qt, SPOT_TARGETS[p], free)
            if qt is not None:
                assert half_sq(SPOT_LENGTHS, qt[0::2], qt[1::2]) >= h0 * (1 - 1e-9)


def test_default_seeds_find_the_multistart_minimum(fast_spot):
    seeds = torque_ik.default_seeds(
        SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS, n_seeds=48, pool=16384, rng_seed=1
    )
    many = torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS, seeds=seeds)
    assert many.success.all()
    gap = (fast_spot.half_sq - many.half_sq) / many.half_sq
    assert gap.max() <= 0.01
    # a different pool with 6x the seeds finds nothing better than the default on most points
    assert np.mean(gap <= 1e-6) >= 0.9


def test_fast_is_fast(fast_spot):
    # benchmark, loosely bounded so that a regression to >10x slower fails
    assert fast_spot.seconds / 32 < 0.05


@pytest.mark.slow
def test_fast_within_one_percent_of_trust_constr_on_spot_welding(fast_spot):
    seeds = torque_ik.default_seeds(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS)
    fast = torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS, seeds=seeds)
    np.testing.assert_array_equal(fast.half_sq, fast_spot.half_sq)  # default seeds are these
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # trust-constr's BFGS/barrier chatter
        ref = torque_reference.min_torque_ik_reference(
            SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS, seeds=seeds, max_iter=300
        )
    assert ref.success.all() and ref.residual.max() < 1e-4
    gap_cost = (fast.cost - ref.cost) / ref.cost
    gap_h = (fast.half_sq - ref.half_sq) / ref.half_sq
    print(
        f"worst gap cost {100 * gap_cost.max():.4f} %, h {100 * gap_h.max():.4f} %; "
        f"fast {1e3 * fast_spot.seconds / 32:.2f} ms/pt, ref {ref.seconds / 32:.2f} s/pt"
    )
    assert gap_cost.max() <= 0.01
    assert gap_h.max() <= 0.01


def test_reference_agrees_on_one_point():
    p = SPOT_TARGETS[10:11]
    seeds = torque_ik.default_seeds(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, p, n_seeds=1)
    fast = torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, p, seeds=seeds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = torque_reference.min_torque_ik_reference(
            SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, p, seeds=seeds
        )
    assert ref.success[0] and ref.residual[0] < 1e-6
    assert fast.half_sq[0] == pytest.approx(ref.half_sq[0], rel=1e-6)
    np.testing.assert_allclose(fast.tip, ref.tip, atol=1e-6)


def test_unreachable_target_fails_without_exception():
    targets = np.array([[1000.0, 0.0, 0.0], SPOT_TARGETS[3]])
    res = torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, targets, eps=1.0)
    assert res.success.tolist() == [False, True]
    assert res.residual[0] > 1.0 and res.residual[1] < 1e-6
    assert not res.feasible
    assert np.all(np.isfinite(res.cost)) and np.all(np.isfinite(res.kappa))


def test_other_robots_and_shared_seeds():
    # two joints: targets from forward kinematics of known configurations are reached
    lengths = np.array([[5.0, 20.0, 0.0], [3.0, 15.0, 10.0]])
    rmin = np.array([8.0, 6.0])
    frame = kinematics.base_frame((0, 0, 0), (0, 0, 1), (1, 0, 0))
    rng = np.random.default_rng(2)
    kap = rng.uniform(0, 1, (6, 2)) / rmin
    th = rng.uniform(0, 2 * np.pi, (6, 2))
    targets = kinematics.forward(
        lengths=lengths,
        kappa=kap,
        theta=th,
        base_position=(0, 0, 0),
        base_tangent=(0, 0, 1),
        base_normal=(1, 0, 0),
    )
    res = torque_ik.min_torque_ik(
        lengths, rmin, frame, targets, payload=0.5, joint_masses=[2.0, 1.0], gravity=(0, -9.81, 0)
    )
    assert res.success.all() and res.residual.max() < 1e-6
    tau = joint_torques(lengths, res.kappa, res.theta, frame, 0.5, [2.0, 1.0], (0, -9.81, 0))
    # no worse than the configuration the target came from
    assert np.all(
        statics.torque_objective(tau)[0]
        <= statics.torque_objective(
            joint_torques(lengths, kap, th, frame, 0.5, [2.0, 1.0], (0, -9.81, 0))
        )[0]
        * (1 + 1e-9)
    )
    # one joint: a 2-D reachable surface, no redundancy; seeds (S, 2m) shared by all targets
    lengths1 = np.array([[4.0, 5 * np.pi, 36.0]])
    target = np.array([[46.0, 0.0, 14.0]])  # docs/METHOD.md closed form (R = 10, theta = 0)
    res1 = torque_ik.min_torque_ik(
        lengths1, [5.0], frame, target, seeds=np.array([[0.05, 0.3], [0.15, 6.0]])
    )
    assert res1.success[0] and res1.residual[0] < 1e-6
    assert res1.kappa[0, 0] == pytest.approx(0.1, rel=1e-6)


def test_input_validation():
    with pytest.raises(ValueError, match=r"seeds must have shape \(2, S, 6\)"):
        torque_ik.min_torque_ik(
            SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS[:2], seeds=np.zeros((3, 4, 6))
        )
    with pytest.raises(ValueError, match=r"targets must have shape \(P, 3\)"):
        torque_ik.min_torque_ik(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="r_min"):
        torque_ik.min_torque_ik(SPOT_LENGTHS, [1.0, 2.0], SPOT_FRAME, SPOT_TARGETS[:2])
    with pytest.raises(ValueError, match="hessian"):
        torque_reference.min_torque_ik_reference(
            SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS[:1], hessian="exact"
        )


def test_kernels_refuse_arrays_that_disagree_and_survive_extreme_values():
    from core.torque.kernels import nearest_kernel, solve_batch_kernel

    kmax, masses, g = 1 / SPOT_RMIN, np.ones(3), np.array([0.0, 0.0, -9.81])
    tg, seeds = SPOT_TARGETS[:2], np.zeros((2, 3, 6))

    def solve(lengths=SPOT_LENGTHS, km=kmax, targets=tg, sd=seeds, payload=1.0, grav=g, p=2):
        out = (np.zeros((p, 6)), np.empty(p), np.empty(p), np.zeros(p, np.int64))
        solve_batch_kernel(lengths, km, SPOT_FRAME, masses, payload, grav, targets, sd, 20,
                           1e-9, *out)  # fmt: skip
        return out

    with pytest.raises(ValueError, match="q_out"):
        solve(p=1)
    with pytest.raises(ValueError, match="seeds"):
        solve(sd=np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="kmax"):
        solve(lengths=SPOT_LENGTHS[:2])
    for v in (np.nan, np.inf, 1e308, -1e308, 1e-300, 0.0):
        solve(sd=np.full((2, 3, 6), v))
        solve(lengths=np.full((3, 3), v))
        solve(payload=v, grav=np.full(3, v))
        res = solve(km=np.full(3, v), targets=np.full((2, 3), v))[2]
        assert not np.any(res <= 1e-9)  # nothing counts as on a non-finite target
    idx = np.empty((2, 4), dtype=np.int64)
    nearest_kernel(np.full((10, 3), np.nan), tg, idx)
    assert np.all(idx == -1)
    with pytest.raises(ValueError, match="one row per target"):
        nearest_kernel(np.zeros((10, 3)), tg, np.empty((3, 4), dtype=np.int64))


def test_default_seeds_are_the_nearest_pool_tips():
    seeds = torque_ik.default_seeds(SPOT_LENGTHS, SPOT_RMIN, SPOT_FRAME, SPOT_TARGETS, n_seeds=5)
    rng = np.random.default_rng(0)  # the pool as documented: drawn from rng_seed 0
    kap = rng.uniform(-1.0, 1.0, (torque_ik.DEFAULT_POOL, 3)) * (1.0 / SPOT_RMIN)
    th = rng.uniform(0.0, 2 * np.pi, (torque_ik.DEFAULT_POOL, 3))
    tips = kinematics.forward(lengths=SPOT_LENGTHS, kappa=kap, theta=th,
                              base_position=SPOT_FRAME[0], base_tangent=SPOT_FRAME[1],
                              base_normal=SPOT_FRAME[2])  # fmt: skip
    d2 = ((SPOT_TARGETS[:, None, :] - tips[None]) ** 2).sum(-1)
    idx = np.argsort(d2, axis=1, kind="stable")[:, :5]
    np.testing.assert_array_equal(seeds[:, :, 0::2], kap[idx])
    np.testing.assert_array_equal(seeds[:, :, 1::2], th[idx])
