"""Reachability and IK under task constraints: approach cones and obstacles, end to end."""

import dataclasses

import numpy as np
import pytest
import trimesh
from helpers import CONSTRAINT_FRAME, CONSTRAINT_LENGTHS, box_at, estimate_constrained, tips_of
from scipy.spatial import cKDTree

from core.constraints import (
    Approach,
    DistanceField,
    Obstacle,
    Obstacles,
    TaskConstraints,
    centerline_points,
    tip_tangents,
)
from core.ik import constrained_ik
from core.kinematics import base_frame, samples
from core.problem import Problem, Robot
from core.reachability import MODES, in_target
from core.workspace import Workspace

R_MIN = (10.22, 8.3, 8.3)
LENGTHS = CONSTRAINT_LENGTHS
FRAME = CONSTRAINT_FRAME
UP = base_frame([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])


def brute_clear(obs, lengths, k, t, frame):
    """Reference clearance: the numpy centre line against trimesh's closest points."""
    pts, _, _ = centerline_points(lengths, k, t, frame, obs.spacing)
    flat = pts.reshape(-1, 3)
    d = np.full(len(flat), np.inf)
    for o in obs.items:
        tri = o.mesh.triangles
        for j, p in enumerate(flat):
            c = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0))
            d[j] = min(d[j], np.linalg.norm(c - p, axis=1).min())
    return np.all(d.reshape(pts.shape[:2]) >= obs.clearance, axis=1)


# ----------------------------------------------------------------------------- approach


def straight_problem(direction, max_angle=1.0, obstacles=None):
    """One joint that can hardly bend (R_min 10 m), pointing up; the target is its tip."""
    robot = Robot(
        lengths=((10.0, 20.0, 10.0),), free=((0, 1),), lower=(20.0,), upper=(20.0,),
        r_min=(10_000.0,), base_tangent=(0.0, 0.0, 1.0), base_normal=(1.0, 0.0, 0.0),
    )  # fmt: skip
    ws = Workspace.from_points([[0.0, 0.0, 40.0]])
    tc = TaskConstraints(Approach.uniform(direction, max_angle, 1), obstacles)
    return Problem("straight", robot, ws, alpha=100.0, constraints=tc)


@pytest.mark.parametrize("mode", ["fast", "paper"])
def test_straight_robot_reaches_along_its_direction_only(mode):
    ok = straight_problem((0.0, 0.0, 1.0)).evaluate([20.0], mode=mode)
    assert ok.reachability == 1.0 and ok.feasible
    cert = (ok.detail.kappa, ok.detail.theta)
    tan = tip_tangents(np.array([[10.0, 20.0, 10.0]]), *cert, UP)
    assert np.degrees(np.arccos(tan[0, 2])) <= 1.0
    reverse = straight_problem((0.0, 0.0, -1.0)).evaluate([20.0], mode=mode)
    assert reverse.reachability == 0.0 and not reverse.feasible


def test_oriented_ik_round_trip_from_fk_seeds():
    """Random configurations give targets and directions (tip and tangent); IK seeded with
    the FK samples nearest in position and direction reaches them within 5 degrees."""
    rng = np.random.default_rng(11)
    s = samples(1, R_MIN, 2**14, "sobol")
    k_true = rng.uniform(0.0, 1.0, (150, 3)) / np.array(R_MIN)
    t_true = rng.uniform(0.0, 2 * np.pi, (150, 3))
    _, targets, dirs = centerline_points(LENGTHS, k_true, t_true, FRAME)
    pk, pt = s.kappa.T.copy(), s.theta.T.copy()
    _, ptips, ptan = centerline_points(LENGTHS, pk, pt, FRAME)
    _, nn = cKDTree(np.hstack([ptips, 10.0 * ptan])).query(np.hstack([targets, 10.0 * dirs]), k=3)
    sol = constrained_ik(
        LENGTHS, R_MIN, FRAME, targets, pk[nn], pt[nn], directions=dirs, max_angle=5.0, eps=0.5
    )
    assert sol.success.mean() >= 0.97
    ok = sol.success
    tips = tips_of(LENGTHS, sol.kappa[ok], sol.theta[ok])
    assert np.linalg.norm(tips - targets[ok], axis=1).max() <= 0.5
    tan = tip_tangents(LENGTHS, sol.kappa[ok], sol.theta[ok], FRAME)
    assert np.degrees(np.arccos(np.clip(np.sum(tan * dirs[ok], axis=1), -1, 1))).max() <= 5.0
    np.testing.assert_allclose(sol.tangent[ok], tan)
    assert np.all(sol.kappa >= 0) and np.all((sol.theta >= 0) & (sol.theta < 2 * np.pi))


# ----------------------------------------------------------------------------- obstacles


def test_obstacle_on_the_way_blocks_the_straight_robot():
    """A crate across the straight robot's only pose makes its target unreachable; moved
    aside by more than the clearance it does not."""
    across = Obstacles.build([Obstacle(box_at((-5, -5, 15), (5, 5, 20)), "crate")], 1.0)
    aside = Obstacles.build([Obstacle(box_at((1.5, -5, 15), (10, 5, 20)), "crate")], 1.0)
    up = (0.0, 0.0, 1.0)
    assert straight_problem(up, 5.0, across).evaluate([20.0], mode="fast").reachability == 0.0
    assert straight_problem(up, 5.0, aside).evaluate([20.0], mode="fast").reachability == 1.0


def test_a_certificate_through_an_obstacle_is_rejected():
    """With a distance field that claims every point is far (a field that lies), the kernels
    accept certificates through the crate: the exact replay rejects every one of them."""
    crate = Obstacles.build([Obstacle(box_at((-5, -5, 15), (5, 5, 20)), "crate")], 1.0)
    f = crate.distance_field
    liar = DistanceField(np.full(f.values.shape, 1e6), f.origin, f.cell, 1e6)
    fooled = dataclasses.replace(crate, distance_field=liar)
    lengths, k, t = np.array([[10.0, 20.0, 10.0]]), np.zeros((1, 1)), np.zeros((1, 1))
    assert (
        fooled.clear(lengths, k, t, UP, exact=False)[0] and not fooled.clear(lengths, k, t, UP)[0]
    )
    robot = Robot(
        lengths=((10.0, 20.0, 10.0),), free=((0, 1),), lower=(20.0,), upper=(20.0,),
        r_min=(10_000.0,), base_tangent=(0.0, 0.0, 1.0), base_normal=(1.0, 0.0, 0.0),
    )  # fmt: skip
    ws = Workspace.from_points([[0.0, 0.0, 40.0]])
    r = estimate_constrained(
        lengths, robot.r_min, UP, ws, TaskConstraints(obstacles=fooled), mode="fast"
    )
    assert r.fraction == 0.0 and np.all(np.isnan(r.kappa))
    free = Problem("p", robot, ws, alpha=100.0).evaluate([20.0], mode="fast")
    assert free.reachability == 1.0  # the same target without the crate


@pytest.fixture(scope="module")
def task():
    """A 60 x 30 x 48 cm box at the edge of reach (as in test_reachability), reached along +y
    within 15 degrees, past a wall beside the robot's first joints."""
    mesh = box_at((-10.0, 135.0, -24.0), (50.0, 165.0, 24.0))
    ws = Workspace.from_mesh(mesh, pitch=3.0)
    wall = Obstacles.build([Obstacle(box_at((5, 20, -30), (12, 40, 30)), "wall")], 1.5)
    tc = TaskConstraints(Approach.uniform([0.0, 1.0, 0.0], 15.0, ws.n_targets), wall)
    return ws, tc


def test_constrained_certificates_replay(task):
    """Every certificate (FK or IK) puts the tip on its target, within the cone, and its
    centre line clear of the wall by trimesh's distances; the result is deterministic."""
    ws, tc = task
    r = estimate_constrained(LENGTHS, R_MIN, FRAME, ws, tc, mode="fast")
    idx = np.flatnonzero(r.reached)
    assert r.n_fk > 0 and r.n_ik > 0 and 0 < idx.size < ws.n_targets
    assert np.all(in_target(ws, tips_of(LENGTHS, r.kappa[idx], r.theta[idx]), idx, 1.0))
    tan = tip_tangents(LENGTHS, r.kappa[idx], r.theta[idx], FRAME)
    assert np.all(tc.approach.ok(tan, idx))
    some = idx[:: max(1, idx.size // 40)]
    assert np.all(brute_clear(tc.obstacles, LENGTHS, r.kappa[some], r.theta[some], FRAME))
    again = estimate_constrained(LENGTHS, R_MIN, FRAME, ws, tc, mode="fast")
    np.testing.assert_array_equal(again.reached, r.reached)
    np.testing.assert_array_equal(again.kappa, r.kappa)


def test_constraints_only_remove_targets(task):
    """The cone and the wall can only make targets unreachable: the constrained estimate
    with the paper's sampling (no IK) reaches a subset of the unconstrained one."""
    from core.reachability import estimate

    ws, tc = task
    cfg = dataclasses.replace(MODES["paper"], n_samples=200_000, ik_every_miss=False)
    free = estimate(LENGTHS, R_MIN, FRAME, ws, settings=cfg, alpha=0.0)
    held = estimate_constrained(LENGTHS, R_MIN, FRAME, ws, tc, settings=cfg, alpha=0.0)
    assert 0 < held.reached.sum() < free.reached.sum()
    assert not np.any(held.reached & ~free.reached)


def test_inactive_constraints_take_the_plain_path():
    """A problem given empty constraints is the plain problem: identical evaluations."""
    robot = Robot(
        lengths=((10.0, 25.0, 0.0), (10.0, 20.0, 0.0), (10.0, 20.0, 45.0)), free=((2, 2),),
        lower=(36.0,), upper=(60.0,), r_min=R_MIN, base_tangent=(0.0, 1.0, 0.0),
        base_normal=(0.0, 0.0, 1.0),
    )  # fmt: skip
    ws = Workspace.from_points([[20.0, 120.0, 5.0], [-30.0, 100.0, 20.0], [0.0, 150.0, 0.0]])
    plain = Problem("p", robot, ws)
    empty = Problem("p", robot, ws, constraints=TaskConstraints())
    assert empty.constraints is None
    a, b = plain.evaluate([45.0], mode="fast"), empty.evaluate([45.0], mode="fast")
    np.testing.assert_array_equal(a.detail.kappa, b.detail.kappa)
    assert a.fitness == b.fitness


def test_problem_refuses_a_base_inside_an_obstacle():
    robot = Robot(
        lengths=((10.0, 20.0, 10.0),), free=((0, 1),), lower=(20.0,), upper=(20.0,),
        r_min=(10.0,),
    )  # fmt: skip
    ws = Workspace.from_points([[0.0, 0.0, 40.0]])
    crate = Obstacles.build([Obstacle(box_at((-1, -1, -1), (1, 1, 1)), "crate")], 0.5)
    with pytest.raises(ValueError, match="lies inside obstacle 0 \\(crate\\)"):
        Problem("p", robot, ws, constraints=TaskConstraints(obstacles=crate))
    with pytest.raises(ValueError, match="gives 1 directions for 2 targets"):
        Problem(
            "p", robot, Workspace.from_points([[0, 0, 30.0], [0, 0, 35.0]]),
            constraints=TaskConstraints(Approach.uniform([0, 0, 1], 5.0, 1)),
        )  # fmt: skip
