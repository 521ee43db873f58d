"""Problems: robot specs, penalty fitness, feasibility and the built-in problems."""

import numpy as np
import pytest

from core.problem import Problem, Robot
from core.problem.builtins import GENERATIONS, NAMES, builtin
from core.workspace import Workspace

ROBOT = dict(
    lengths=((0.0, 0.0, 0.0), (0.0, 0.0, 5.0)),
    free=((0, 0), (0, 1), (1, 1)),
    lower=(1.0, 1.0, 1.0),
    upper=(10.0, 20.0, 20.0),
    r_min=(10.0, 8.0),
)


def test_lengths_of_places_free_values_and_keeps_fixed_ones():
    r = Robot(**ROBOT)
    np.testing.assert_array_equal(r.lengths_of([2.0, 3.0, 4.0]), [[2, 3, 0], [0, 4, 5]])
    assert r.names == ["l_b1", "l_s1", "l_s2"]


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(lower=(1.0, 30.0, 1.0)), r"bounds of l_s1: lower 30.0 > upper 20.0"),
        (dict(lower=(-1.0, 1.0, 1.0)), r"lower bound of l_b1 must be >= 0"),
        (dict(upper=(10.0, np.nan, 20.0)), "bounds must be finite"),
        (dict(r_min=(10.0, 0.0)), "r_min must hold 2 positive finite radii"),
        (dict(free=((0, 0), (0, 0), (1, 1))), "free lengths must not repeat"),
        (dict(free=((0, 0), (0, 1), (2, 1))), r"free length \(2, 1\) is not a joint part"),
        (dict(lower=(1.0, 1.0)), "one bound per free length"),
        (dict(base_tangent=(0.0, 0.0, 0.0)), "base_tangent must be non-zero"),
        (dict(joint_masses=(1.0,)), "joint_masses must hold 2 masses"),
    ],
)
def test_bad_robot_specs_are_rejected(change, message):
    with pytest.raises(ValueError, match=message):
        Robot(**{**ROBOT, **change})


def test_bad_designs_are_rejected():
    r = Robot(**ROBOT)
    with pytest.raises(ValueError, match=r"design must have 3 lengths"):
        r.lengths_of([1.0, 2.0])
    with pytest.raises(ValueError, match="design lengths must be finite"):
        r.lengths_of([1.0, np.inf, 2.0])


def small_problem(**kw):
    ws = Workspace.from_points([[0.0, 3.0, 23.0], [0.0, 0.0, 100.0]])
    return Problem("p", Robot(**ROBOT), ws, **kw)


def test_penalty_fitness_uses_percent():
    p = small_problem(alpha=95.0, sigma=0.33)
    assert p.penalty_fitness(100.0, 0.90) == pytest.approx(100.0 + 0.33 * 5.0)
    assert p.penalty_fitness(100.0, 0.97) == 100.0


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(alpha=0.0), r"alpha is a percentage in \(0, 100\]"),
        (dict(alpha=101.0), r"alpha is a percentage"),
        (dict(objective="mass"), "objective must be one of"),
        (dict(sigma=-1.0), "sigma must be a non-negative number"),
        (dict(epsilon=0.0), "epsilon must be a positive length"),
    ],
)
def test_bad_problem_settings(kw, message):
    with pytest.raises(ValueError, match=message):
        small_problem(**kw)


def test_point_problem_evaluation_reaches_the_near_point_only():
    """The robot is 25 cm long: a point bent slightly off its axis is reachable, 100 cm is not."""
    p = small_problem(alpha=50.0)
    ev = p.evaluate([5.0, 5.0, 10.0], mode="fast")
    np.testing.assert_array_equal(ev.reached, [True, False])
    assert ev.reachability == 0.5 and ev.feasible
    assert ev.objective == 20.0 and ev.fitness == 20.0
    strict = small_problem(alpha=100.0)
    ev = strict.evaluate([5.0, 5.0, 10.0], mode="fast")
    assert not ev.feasible and ev.fitness == pytest.approx(20.0 + 0.33 * 50.0)


def test_builtin_problems_match_the_design_brief():
    assert NAMES[:3] == ("mobile_platform", "deep_sea_mining", "spot_welding")
    mp = builtin("mobile_platform")
    assert mp.objective == "total_length" and mp.alpha == 95.0 and mp.n_var == 7
    np.testing.assert_array_equal(mp.robot.lower, (4, 2.675, 4, 2.173, 4, 2.173, 36))
    np.testing.assert_array_equal(mp.robot.upper, (30, 32.1, 30, 26.076, 30, 26.076, 60))
    assert mp.robot.r_min == (10.22, 8.3, 8.3)
    assert mp.workspace.kind == "mesh" and mp.workspace.source == "mobile_platform"
    ds = builtin("deep_sea_mining")
    assert ds.workspace.bodies == 2 and ds.robot.base_tangent == (0.0, 0.0, 1.0)
    sw = builtin("spot_welding")
    assert sw.objective == "total_min_torque" and sw.alpha == 100.0
    assert sw.workspace.n_targets == 32 and GENERATIONS["spot_welding"] == 30
    with pytest.raises(ValueError, match="unknown built-in problem 'moon'"):
        builtin("moon")


def test_longest_mobile_platform_robot_reaches_everything_and_shortest_nothing():
    p = builtin("mobile_platform")
    lo, hi = p.robot.bounds
    ev = p.evaluate(hi, mode="fast")
    assert ev.reachability == 1.0 and ev.feasible and ev.objective == pytest.approx(hi.sum())
    ev = p.evaluate(lo, mode="fast")
    assert ev.reachability == 0.0 and not ev.feasible
    assert ev.fitness == pytest.approx(lo.sum() + 0.33 * 95.0)


def test_torque_objective_improves_on_the_reaching_configurations():
    """Each point's least torque is at most the torque of the configuration that reached it,
    and the objective is their sum (N m)."""
    from core.torque import tip_and_torques, torque_objective

    p = builtin("spot_welding")
    x = np.array(p.default_design)
    ev = p.evaluate(x, mode="fast")
    assert ev.feasible and ev.reachability == 1.0
    cost = np.array(ev.torque["cost"])
    assert ev.objective == pytest.approx(cost.sum())
    rb = p.robot
    d = ev.detail
    _, taus = tip_and_torques(
        rb.lengths_of(x), d.kappa, d.theta, rb.frame0, rb.payload, rb.masses, rb.gravity
    )
    at_cert = torque_objective(taus)[1]
    assert np.all(cost <= at_cert + 1e-9)
    # gravity torque of 4 kg held at least ~50 cm out, at every point: a sane magnitude
    assert np.all(cost > 9.81 * 4 * 0.3)


def test_unreachable_weld_points_make_the_design_infeasible():
    p = builtin("spot_welding")
    ev = p.evaluate(np.array(p.robot.lower), mode="fast")
    assert not ev.feasible and ev.reachability < 1.0
    assert not ev.estimated  # the torque objective keeps every count exact
    assert len(ev.torque["cost"]) == 32 and ev.objective > 0


def test_estimated_evaluations_are_certified_infeasible_and_the_rest_exact():
    """Random mobile_platform designs: an evaluation flagged estimated is infeasible and its
    exact reachability lies below alpha - retry_band; every other evaluation, the feasible
    ones included, equals the exact count. The penalty uses the estimated fraction."""
    from core.reachability import MODES, estimate

    p = builtin("mobile_platform")
    lo, hi = p.robot.bounds
    rng = np.random.default_rng(4)
    X = lo + rng.random((10, lo.size)) * (hi - lo)
    X = np.vstack([X, p.default_design])
    cut = p.alpha / 100.0 - MODES["fast"].retry_band
    flags = []
    for x in X:
        ev = p.evaluate(x, mode="fast")
        exact = estimate(
            p.robot.lengths_of(x), p.robot.r_min, p.robot.frame0, p.workspace, mode="fast",
            seed=p.seed, alpha=p.alpha / 100.0, eps=p.epsilon, allow_estimate=False,
        )  # fmt: skip
        flags.append(ev.estimated)
        assert ev.to_dict()["estimated"] == ev.estimated == ev.detail.estimated
        if ev.estimated:
            assert not ev.feasible and exact.fraction < cut and ev.reachability < cut
            assert np.all(exact.reached[ev.reached])
            assert abs(ev.reachability - exact.fraction) < 0.05
        else:
            assert ev.reachability == exact.fraction
            np.testing.assert_array_equal(ev.reached, exact.reached)
        assert ev.fitness == pytest.approx(p.penalty_fitness(ev.objective, ev.reachability))
    assert any(flags) and not all(flags)
    assert not flags[-1]  # the default design is feasible: exact


def test_one_design_check_names_the_lengths_and_bounds():
    robot = builtin("mobile_platform").robot
    x = [10.0, 20.0, 10.0, 20.0, 10.0, 20.0, 45.0]
    assert robot.check_design(x) == tuple(x)
    with pytest.raises(ValueError, match=r"^default_design has 2 lengths; the robot has 7 free "
                       r"lengths \(l_b1, l_s1, l_b2, l_s2, l_b3, l_s3, l_t3\)$"):  # fmt: skip
        robot.check_design([1.0, 2.0])
    with pytest.raises(ValueError, match=r"^x: l_t3 = 99 lies outside \[36, 60\]$"):
        robot.check_design([*x[:6], 99.0], "x")
    with pytest.raises(ValueError, match=r"l_b1 = nan lies outside"):
        robot.check_design([float("nan"), *x[1:]])
