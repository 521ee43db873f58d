"""Task constraints: tip tangents, approach cones, obstacle distances and clearance checks."""

import math

import numpy as np
import pytest
import trimesh
from helpers import CONSTRAINT_FRAME, CONSTRAINT_LENGTHS, box_at, tips_of

from core.constraints import (
    Approach,
    DistanceField,
    Obstacle,
    Obstacles,
    TaskConstraints,
    centerline_points,
    point_triangle_sq,
    tip_tangents,
)
from core.ik import tip_tangent_jacobian_into
from core.kinematics import base_frame, tips_block

R_MIN = np.array([10.22, 8.3, 8.3])
LENGTHS = CONSTRAINT_LENGTHS
FRAME = CONSTRAINT_FRAME


def configs(n, seed=0, signed=False):
    rng = np.random.default_rng(seed)
    lo = -1.0 if signed else 0.0
    return rng.uniform(lo, 1.0, (n, 3)) / R_MIN, rng.uniform(0.0, 2 * np.pi, (n, 3))


# ----------------------------------------------------------------------------- tangents


def test_tip_tangent_is_the_derivative_of_the_tip_along_the_backbone():
    """Lengthening the last top (or, without one, the last spine at fixed curvature) moves
    the tip along its tangent: central differences of forward() give the tangent."""
    k, t = configs(50, seed=1, signed=True)
    tan = tip_tangents(LENGTHS, k, t, FRAME)
    np.testing.assert_allclose(np.linalg.norm(tan, axis=1), 1.0, atol=1e-14)
    h = 1e-5
    no_top = LENGTHS.copy()
    no_top[2, 2] = 0.0
    for base, part, want in ((LENGTHS, 2, tan), (no_top, 1, tip_tangents(no_top, k, t, FRAME))):
        plus, minus = base.copy(), base.copy()
        plus[2, part] += h
        minus[2, part] -= h
        fd = (tips_of(plus, k, t) - tips_of(minus, k, t)) / (2 * h)
        np.testing.assert_allclose(fd, want, atol=1e-8)


def test_compiled_tangents_match_the_reference_walk():
    """The FK kernel's tip frame and the IK's tip tangent equal the plain-numpy walk."""

    k, t = configs(200, seed=2)
    _, tips, tan = centerline_points(LENGTHS, k, t, FRAME)

    st = np.empty((12, 200))
    tips_block(LENGTHS, k.T.copy(), np.cos(t).T.copy(), np.sin(t).T.copy(), FRAME, 0, 200, st)
    out = st[:6].T
    np.testing.assert_allclose(out[:, :3], tips, atol=1e-12)
    np.testing.assert_allclose(out[:, 3:], tan, atol=1e-14)
    tip, tn, jac, sc = np.empty(3), np.empty(3), np.empty((6, 6)), np.empty((3, 15))
    for q in range(0, 200, 20):
        tip_tangent_jacobian_into(LENGTHS, k[q], t[q], FRAME, tip, tn, jac, sc)
        np.testing.assert_allclose(tn, tan[q], atol=1e-14)
        np.testing.assert_allclose(tip, tips[q], atol=1e-12)


def test_tangent_jacobian_matches_finite_differences():
    """Rows 3-5 are the tip frame's angular velocity w: dt/dq = w x t (central differences)."""
    k, t = configs(20, seed=3, signed=True)
    tip, tn, jac, sc = np.empty(3), np.empty(3), np.empty((6, 6)), np.empty((3, 15))
    h = 1e-6
    for q in range(20):
        tip_tangent_jacobian_into(LENGTHS, k[q], t[q], FRAME, tip, tn, jac, sc)
        for c in range(6):
            kp, km, tp, tm = k[q].copy(), k[q].copy(), t[q].copy(), t[q].copy()
            if c % 2 == 0:
                kp[c // 2] += h
                km[c // 2] -= h
            else:
                tp[c // 2] += h
                tm[c // 2] -= h
            fd = (
                tip_tangents(LENGTHS, kp[None], tp[None], FRAME)[0]
                - tip_tangents(LENGTHS, km[None], tm[None], FRAME)[0]
            ) / (2 * h)
            np.testing.assert_allclose(np.cross(jac[3:, c], tn), fd, atol=1e-7)
            fdp = tips_of(LENGTHS, kp[None], tp[None]) - tips_of(LENGTHS, km[None], tm[None])
            np.testing.assert_allclose(jac[:3, c], fdp[0] / (2 * h), rtol=1e-6, atol=1e-5)


def test_centerline_points_spacing_and_ends():
    """Points start at the base, end at the tip, and consecutive ones are at most the spacing
    apart along the curve (so, as chords, too)."""
    k, t = configs(30, seed=4)
    pts, _, _ = centerline_points(LENGTHS, k, t, FRAME, spacing=0.75)
    np.testing.assert_allclose(pts[:, 0], np.broadcast_to(FRAME[0], (30, 3)))
    np.testing.assert_allclose(pts[:, -1], tips_of(LENGTHS, k, t), atol=1e-12)
    steps = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    assert steps.max() <= 0.75 + 1e-12
    # ceil(10 / .75) + ceil(25 / .75) + ... + 1 base point
    count = 1 + sum(math.ceil(v / 0.75) for v in LENGTHS.ravel() if v > 0)
    assert pts.shape == (30, count, 3)


# ----------------------------------------------------------------------------- approach


def test_approach_cone():
    ap = Approach.uniform([0.0, 0.0, 2.0], 10.0, 3)
    np.testing.assert_allclose(ap.directions, [[0, 0, 1]] * 3)
    a = math.radians(9.999)
    b = math.radians(10.001)
    tangents = np.array([[math.sin(a), 0, math.cos(a)], [0, math.sin(b), math.cos(b)], [0, 0, -1]])
    np.testing.assert_array_equal(ap.ok(tangents, np.arange(3)), [True, False, False])
    np.testing.assert_allclose(ap.angles(tangents, np.arange(3)), [9.999, 10.001, 180.0])
    with pytest.raises(ValueError, match="max_angle must lie in"):
        Approach.uniform([0, 0, 1], 0.0, 3)
    with pytest.raises(ValueError, match="non-zero"):
        Approach(np.zeros((2, 3)), 5.0)


# ----------------------------------------------------------------------------- distances


def brute_distance(mesh, points):
    """Reference: trimesh's exact closest point on every triangle, the nearest one kept."""
    tri = mesh.triangles
    out = []
    for p in np.atleast_2d(points):
        c = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), axis=0))
        out.append(np.linalg.norm(c - p, axis=1).min())
    return np.array(out)


def test_point_triangle_distance_matches_trimesh():
    rng = np.random.default_rng(5)
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=5.0)
    pts = rng.normal(0.0, 8.0, (300, 3))
    mine = np.array([min(math.sqrt(point_triangle_sq(*p, t)) for t in mesh.triangles) for p in pts])
    np.testing.assert_allclose(mine, brute_distance(mesh, pts), atol=1e-12)
    # a degenerate (flat) triangle is its edges
    flat = np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0]])
    assert point_triangle_sq(2.0, 1.0, 0.0, flat) == pytest.approx(1.0)


@pytest.fixture(scope="module")
def post():
    """A 10 x 6 x 10 cm post beside the robot's first straight part."""
    return Obstacles.build([Obstacle(box_at((15, 4, -5), (25, 10, 5)), "post")], 1.5)


def test_exact_distances_and_field_bound(post):
    """distances() is exact below its cap and a lower bound above it (against trimesh); the
    field's bound never exceeds
    the true distance and is within its slack plus a cell of it near the surface."""
    rng = np.random.default_rng(6)
    pts = rng.uniform((5, -6, -15), (35, 20, 15), (3000, 3))
    true = brute_distance(post.items[0].mesh, pts)
    cap = post.clearance + 1.0
    d = post.distances(pts)
    close = true < cap
    np.testing.assert_allclose(d[close], true[close], atol=1e-12)
    assert np.all((d[~close] >= cap) & (d[~close] <= true[~close] + 1e-12))
    lb = post.distance_field.lower_bound(pts)
    assert np.all(lb <= true + 1e-12)
    near = true < post.distance_field.cap - post.distance_field.cell
    assert near.sum() > 200
    assert np.all(
        true[near] - lb[near] <= post.distance_field.slack + 0.25 * post.distance_field.cell
    )
    # far from the grid the bound grows with the distance
    far = np.array([[200.0, 0.0, 0.0]])
    assert post.distance_field.lower_bound(far)[0] == pytest.approx(175.0, abs=5.0)


def test_field_kernel_matches_brute_force():
    mesh = box_at((0, 0, 0), (4, 3, 2))
    f = DistanceField.build(mesh.triangles, 0.5, 2.0)
    nodes = f.origin + 0.5 * np.argwhere(np.ones(f.values.shape, bool))
    ref = np.minimum(brute_distance(mesh, nodes), 2.0).reshape(f.values.shape)
    np.testing.assert_allclose(f.values, ref, atol=1e-12)


# ----------------------------------------------------------------------------- clearance


def straight(length, m=1):
    return np.array([[0.0, length, 0.0]] * m), np.zeros((1, m)), np.zeros((1, m))


@pytest.mark.parametrize("offset", [1.001, 0.999])
def test_straight_robot_next_to_a_box(offset):
    """A straight robot along z from the origin, a box whose nearest face is offset *
    clearance away: clear just above the clearance, blocked just below, by the exact replay;
    the kernels' bound agrees once the gap exceeds its slack and never clears a blocked one."""
    clearance = 2.0
    lengths, k, t = straight(40.0)
    frame = base_frame([0, 0, 0], [0, 0, 1], [1, 0, 0])
    gap = offset * clearance
    obs = Obstacles.build([Obstacle(box_at((gap, -5, 10), (gap + 10, 5, 30)), "box")], clearance)
    assert obs.clear(lengths, k, t, frame)[0] == (offset > 1.0)
    assert not (obs.clear(lengths, k, t, frame, exact=False)[0] and offset < 1.0)
    wide = gap + obs.distance_field.slack + 0.01
    far = Obstacles.build([Obstacle(box_at((wide, -5, 10), (wide + 10, 5, 30)), "box")], clearance)
    assert far.clear(lengths, k, t, frame, exact=False)[0]
    assert far.clear(lengths, k, t, frame)[0]


def test_clearance_kernels_against_the_reference(post):
    """The exact replay equals the plain-numpy centre line measured against trimesh; the field
    check never clears what the replay blocks."""
    k, t = configs(3000, seed=7)
    exact = post.clear(LENGTHS, k, t, FRAME)
    fast = post.clear(LENGTHS, k, t, FRAME, exact=False)
    assert 0 < exact.sum() < len(exact)
    assert not np.any(fast & ~exact)
    assert fast.sum() >= 0.9 * exact.sum()
    rng = np.random.default_rng(8)
    some = rng.choice(len(k), 150, replace=False)
    pts, _, _ = centerline_points(LENGTHS, k[some], t[some], FRAME, post.spacing)
    d = brute_distance(post.items[0].mesh, pts.reshape(-1, 3)).reshape(pts.shape[:2])
    np.testing.assert_array_equal(exact[some], np.all(d >= post.clearance, axis=1))


def test_base_inside_or_too_close_is_refused():
    with pytest.raises(ValueError, match="lies inside obstacle 0"):
        Obstacles.build([Obstacle(box_at((-1, -1, -1), (1, 1, 1)), "crate")], 1.0).check_base(
            (0, 0, 0)
        )
    near = Obstacles.build([Obstacle(box_at((0.5, -1, -1), (2, 1, 1)), "crate")], 1.0)
    with pytest.raises(ValueError, match=r"lies 0.5 cm from an obstacle, less than the clearance"):
        near.check_base((0, 0, 0))
    near.check_base((-0.5, 0, 0))  # exactly the clearance: allowed


def test_obstacle_mesh_checks():
    open_mesh = trimesh.creation.box()
    open_mesh.update_faces(np.arange(len(open_mesh.faces) - 1))
    with pytest.raises(ValueError, match="not watertight"):
        Obstacle(open_mesh, "open")


def test_replay_checks_both_constraints(post):
    """TaskConstraints.replay: approach and exact clearance, per certificate."""
    k, t = configs(500, seed=9)
    tan = tip_tangents(LENGTHS, k, t, FRAME)
    ap = Approach.uniform([1.0, 0.0, 0.0], 45.0, 500)
    tc = TaskConstraints(approach=ap, obstacles=post)
    ok, tangents = tc.replay(LENGTHS, k, t, FRAME, np.arange(500))
    np.testing.assert_allclose(tangents, tan)
    want = (tan[:, 0] >= math.cos(math.radians(45.0))) & post.clear(LENGTHS, k, t, FRAME)
    np.testing.assert_array_equal(ok, want)
    assert 0 < ok.sum() < 500
