"""Position IK: FK -> IK -> FK round trips, bounds, unreachable targets."""

import numpy as np
import pytest

from core.ik import position_ik
from core.kinematics import base_frame, forward_from

R_MIN = np.array([10.22, 8.3, 8.3])
LENGTHS = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])
FRAME = base_frame([1.0, -2.0, 3.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])


def fk(k, t, lengths=LENGTHS, frame=FRAME):
    return forward_from(lengths, k, t, frame)


def random_configs(rng, n):
    return rng.random((n, 3)) / R_MIN, rng.random((n, 3)) * 2 * np.pi


def test_fk_ik_fk_round_trip_from_unrelated_seeds():
    rng = np.random.default_rng(0)
    k, t = random_configs(rng, 200)
    targets = fk(k, t)
    sk, st = random_configs(rng, 200 * 4)
    sol = position_ik(
        LENGTHS,
        R_MIN,
        FRAME,
        targets,
        sk.reshape(200, 4, 3),
        st.reshape(200, 4, 3),
        eps=1e-4,
        stop_tol=1e-7,
        max_iter=200,
    )
    # a random seed may sit in another local minimum: demand nearly all, and precision where
    # it succeeds (the tip is replayed through forward)
    assert sol.success.mean() >= 0.97
    assert np.median(sol.residual) <= 1e-7
    np.testing.assert_allclose(
        fk(sol.kappa, sol.theta)[sol.success], targets[sol.success], atol=1e-4
    )


def test_solution_respects_bounds_and_is_canonical():
    rng = np.random.default_rng(1)
    k, t = random_configs(rng, 100)
    targets = fk(k, t)
    sk, st = random_configs(rng, 100)
    sol = position_ik(LENGTHS, R_MIN, FRAME, targets, sk[:, None], st[:, None], eps=1.0)
    assert np.all(sol.kappa >= 0) and np.all(sol.kappa <= 1 / R_MIN + 1e-15)
    assert np.all(sol.theta >= 0) and np.all(sol.theta < 2 * np.pi)


def test_seed_at_solution_needs_no_iteration():
    rng = np.random.default_rng(2)
    k, t = random_configs(rng, 10)
    sol = position_ik(LENGTHS, R_MIN, FRAME, fk(k, t), k[:, None], t[:, None], eps=1.0)
    assert np.all(sol.success)
    np.testing.assert_array_equal(sol.iterations, 0)


def test_straight_target_reached_at_zero_curvature_bound():
    """The fully stretched robot's tip needs kappa = 0 on every joint."""
    tip = FRAME[0] + LENGTHS.sum() * FRAME[1]
    rng = np.random.default_rng(3)
    sk, st = random_configs(rng, 4)
    sol = position_ik(
        LENGTHS, R_MIN, FRAME, tip[None], sk[None], st[None], eps=1.0, stop_tol=1e-3, max_iter=300
    )
    assert sol.success[0]
    assert sol.residual[0] <= 1e-3


def test_unreachable_targets_fail_without_exception():
    far = FRAME[0] + np.array([[500.0, 0, 0], [0, 0, 186.0]])  # reach is 185 cm
    rng = np.random.default_rng(4)
    sk, st = random_configs(rng, 6)
    sol = position_ik(LENGTHS, R_MIN, FRAME, far, sk.reshape(2, 3, 3), st.reshape(2, 3, 3))
    assert not sol.success.any()
    assert np.all(sol.residual > 1.0)


def test_seed_shape_is_checked():
    with pytest.raises(ValueError, match=r"seeds must have shape \(2, S, 3\)"):
        position_ik(LENGTHS, R_MIN, FRAME, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((2, 3)))
