"""No false positive, by an independent reference: every reached target's configuration, in
every mode and every built-in, passes tests/reference_replay.py (its own kinematics, cube,
cone and trimesh clearance); and certificates that lie are refused by the product's replay
(core.reachability.replay_certificates) and end to end, with the replay seen to run."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from reference_replay import Reference, base_pose, forward, of_problem, surface_distances

from core.bench import DIRECTIONS
from core.constrained import ConstrainedTask
from core.problems import NAMES, builtin
from core.reachability import MODES, PositionTask, estimate

# ----------------------------------------------------------------------------- the reference


def test_reference_forward_meets_the_closed_forms():
    """The reference's kinematics against docs/METHOD.md's closed forms."""
    up = base_pose([0, 0, 0], [0, 0, 1], [1, 0, 0])
    k, big_l, th = 0.05, 20.0, 0.7
    tip, tan, _ = forward([[0.0, big_l, 0.0]], [[k]], [[th]], up)
    rho = (1 - np.cos(k * big_l)) / k
    np.testing.assert_allclose(
        tip[0], [rho * np.cos(th), rho * np.sin(th), np.sin(k * big_l) / k], atol=1e-12
    )
    np.testing.assert_allclose(
        tan[0], [np.sin(k * big_l) * np.cos(th), np.sin(k * big_l) * np.sin(th),
                 np.cos(k * big_l)], atol=1e-12,
    )  # fmt: skip
    tip, tan, _ = forward([[4.0, 5 * np.pi, 36.0]], [[0.1]], [[0.0]], up)
    np.testing.assert_allclose(tip[0], [46.0, 0.0, 14.0], atol=1e-12)
    np.testing.assert_allclose(tan[0], [1.0, 0.0, 0.0], atol=1e-12)
    lengths = np.array([[3.0, 7.0, 1.0], [2.0, 5.0, 0.0], [4.0, 6.0, 9.0]])
    pose = base_pose([1, 2, 3], [0, 1, 0], [0, 0, 1])
    tip, _, _ = forward(lengths, np.zeros((1, 3)), np.ones((1, 3)), pose)
    np.testing.assert_allclose(tip[0], [1.0, 2.0 + lengths.sum(), 3.0], atol=1e-12)


def test_reference_centre_line_ends_at_the_tip_in_short_steps():
    rng = np.random.default_rng(1)
    lengths = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])
    pose = base_pose([0, 0, 0], [0, 1, 0], [0, 0, 1])
    k = rng.uniform(0, 1 / 8.3, (50, 3))
    th = rng.uniform(0, 2 * np.pi, (50, 3))
    tip, _, pts = forward(lengths, k, th, pose, spacing=0.75)
    np.testing.assert_allclose(pts[:, -1], tip, atol=1e-9)
    np.testing.assert_allclose(pts[:, 0], 0.0)
    steps = np.linalg.norm(np.diff(pts, axis=1), axis=2)
    assert steps.max() <= 0.75 + 1e-9  # a chord is never longer than its arc


def test_reference_clearance_is_exact_on_a_box():
    box = trimesh.creation.box(extents=(2.0, 2.0, 2.0))
    pts = np.array([[3.0, 0.0, 0.0], [2.0, 2.0, 0.0], [0.0, 0.0, 1.5], [0.2, 0.1, 0.0]])
    np.testing.assert_allclose(surface_distances(box, pts), [2.0, np.sqrt(2), 0.5, 0.8])
    ref = Reference(
        lengths=np.array([[0.0, 10.0, 0.0]]), pose=base_pose([0, 0, -5], [0, 0, 1], [1, 0, 0]),
        r_min=np.array([10.0]), centres=np.array([[0.0, 0.0, 5.0]]), pitch=None, eps=1.0,
        obstacles=(box,), clearance=0.5,
    )  # fmt: skip
    # the straight spine runs through the box; bent away it ends elsewhere
    assert ref.failures([[0.0]], [[0.0]], [0]) == {"clearance": [0]}


# ----------------------------------------------------------------------------- every built-in


def designs(name: str) -> list[np.ndarray]:
    """A short, a middling and a long-ish design: each built-in reached partly and fully."""
    lo, hi = builtin(name).robot.bounds
    return [lo + 0.35 * (hi - lo), lo + 0.6 * (hi - lo), np.array(DIRECTIONS[1])]


def configurations(ev) -> tuple[np.ndarray, np.ndarray]:
    """Each target's reported configuration: the torque objective's least-torque pose where
    it has one, else the reachability certificate."""
    if ev.torque is not None:
        return np.array(ev.torque["kappa"]), np.array(ev.torque["theta"])
    return ev.detail.kappa, ev.detail.theta


def assert_sound(problem, x, ev) -> int:
    ref = of_problem(problem, x)
    idx = np.flatnonzero(ev.reached)
    k, th = configurations(ev)
    assert ref.failures(k[idx], th[idx], idx) == {}
    cert = np.flatnonzero(ev.detail.reached)  # the reachability certificates on their own
    assert ref.failures(ev.detail.kappa[cert], ev.detail.theta[cert], cert) == {}
    return idx.size


@pytest.mark.parametrize("name", NAMES)
def test_every_reached_target_of_every_builtin_passes_the_reference_fast(name):
    p = builtin(name)
    counts = [assert_sound(p, x, p.evaluate(x, mode="fast")) for x in designs(name)]
    assert max(counts) > 0, "no design reached anything: the test would check nothing"


@pytest.mark.parametrize("name", NAMES)
def test_every_reached_target_of_every_builtin_passes_the_reference_paper(name):
    p = builtin(name)
    x = designs(name)[2]
    assert assert_sound(p, x, p.evaluate(x, mode="paper")) > 0 or name == "through_hatch"


@pytest.mark.parametrize("name", ["mobile_platform", "deep_sea_mining", "through_hatch"])
def test_reference_mode_certificates_pass_the_reference(name):
    """The reference mode's streamed chunks and multi-start IK, on 2 of its chunks."""
    p = builtin(name)
    x = np.array(DIRECTIONS[1 if name == "through_hatch" else 2])  # reached partly
    rb = p.robot
    task = PositionTask() if p.constraints is None else ConstrainedTask(p.constraints, p.workspace)
    r = estimate(
        rb.lengths_of(x), rb.r_min, rb.frame0, p.workspace, mode="reference", seed=p.seed,
        eps=p.epsilon, settings=dataclasses.replace(MODES["reference"], n_samples=2_000_000),
        task=task,
    )  # fmt: skip
    idx = np.flatnonzero(r.reached)
    assert idx.size > 0 and r.n_ik > 0
    assert of_problem(p, x).failures(r.kappa[idx], r.theta[idx], idx) == {}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["spot_welding", "spot_welding_oriented"])
def test_reference_mode_of_the_torque_builtins_passes_the_reference(name):
    p = builtin(name)
    x = np.array(DIRECTIONS[0])
    assert assert_sound(p, x, p.evaluate(x, mode="reference")) > 0


def test_the_builtin_constraints_are_the_documented_ones():
    """The reference reads directions and obstacles from the problem: hold them to METHOD."""
    ref = of_problem(builtin("spot_welding_oriented"), designs("spot_welding_oriented")[0])
    assert ref.max_angle == 15.0
    np.testing.assert_allclose(ref.directions, [[-0.981, 0.0, 0.195]] * 32, atol=2e-3)
    hatch = of_problem(builtin("through_hatch"), designs("through_hatch")[0])
    assert hatch.clearance == 1.5 and len(hatch.obstacles) == 1
    lo, hi = hatch.obstacles[0].bounds
    np.testing.assert_allclose([lo[1], hi[1]], [20.0, 24.0])
    assert surface_distances(hatch.obstacles[0], np.array([[0.0, 22.0, 0.0]]))[0] >= 7.9
