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

from core.constraints import Approach, TaskConstraints
from core.problem.builtins import NAMES, builtin
from core.reachability import (
    MODES,
    ConstrainedTask,
    PositionTask,
    estimate,
    replay_certificates,
)
from core.run.bench import DIRECTIONS
from core.workspace import Workspace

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
    assert assert_sound(p, x, p.evaluate(x, mode="paper")) > 0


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


# ----------------------------------------------------------------------------- lying certificates


def certificates(p, x, task=None, **kw):
    """(lengths, reachability) of design x of problem p by its FK samples alone (no IK)."""
    rb = p.robot
    lengths = rb.lengths_of(x)
    settings = kw.pop("settings", dataclasses.replace(MODES["paper"], n_samples=300_000))
    r = estimate(
        lengths, rb.r_min, rb.frame0, kw.pop("ws", p.workspace), mode="paper", seed=p.seed,
        eps=p.epsilon, ik_band_low=2.0, settings=settings, task=task or PositionTask(), **kw,
    )  # fmt: skip
    return lengths, r


def replay(p, lengths, kappa, theta, targets, task=None, ws=None):
    rb = p.robot
    return replay_certificates(
        lengths, rb.r_min, rb.frame0, ws or p.workspace, kappa, theta, targets, p.epsilon, task
    )


@pytest.fixture(scope="module")
def honest():
    """mobile_platform's FK certificates of a design that reaches most of it."""
    p = builtin("mobile_platform")
    x = np.array(DIRECTIONS[2])
    lengths, r = certificates(p, x)
    idx = np.flatnonzero(r.reached)
    assert idx.size > 100
    return p, x, lengths, r, idx


def test_honest_certificates_pass_the_replay(honest):
    p, _x, lengths, r, idx = honest
    assert replay(p, lengths, r.kappa[idx], r.theta[idx], idx).all()


def test_a_certificate_for_another_cell_is_rejected(honest):
    """Each certificate claimed for a target at least two cells from its own."""
    p, x, lengths, r, idx = honest
    pts = p.workspace.points
    other = np.array([idx[np.argmax(np.linalg.norm(pts[idx] - pts[i], axis=1))] for i in idx])
    assert np.linalg.norm(pts[other] - pts[idx], axis=1).min() > 2 * p.workspace.pitch
    assert not of_problem(p, x).ok(r.kappa[idx], r.theta[idx], other).any()
    assert not replay(p, lengths, r.kappa[idx], r.theta[idx], other).any()
    # the neighbouring cell too, and a missing (NaN) certificate
    ws = p.workspace
    nb = {tuple(c): t for t, c in enumerate(ws.index)}
    pairs = [(i, nb[c]) for i in idx if (c := (*ws.index[i][:2], ws.index[i][2] + 1)) in nb]
    a, b = np.array(pairs).T
    assert not replay(p, lengths, r.kappa[a], r.theta[a], b).any()
    nan = np.full((1, 3), np.nan)
    assert not replay(p, lengths, nan, nan, idx[:1]).any()


def test_a_curvature_outside_its_bounds_is_rejected_even_on_target(honest):
    """Bent harder than r_min allows (or backwards), a configuration's tip is made the target
    itself: the tip test passes, the bounds must not."""
    p, x, lengths, _r, _idx = honest
    kmax = 1.0 / np.asarray(p.robot.r_min)
    rng = np.random.default_rng(3)
    th = rng.uniform(0, 2 * np.pi, (6, 3))
    k = rng.uniform(0.2, 0.9, (6, 3)) * kmax
    k[0, 0], k[1, 1], k[2, 2] = 1.5 * kmax[0], 1.01 * kmax[1], 3.0 * kmax[2]
    k[3, 0], k[4, 2] = -0.3 * kmax[0], -1e-6
    ref = of_problem(p, x)
    tips = forward(ref.lengths, k, th, ref.pose)[0]
    ws = Workspace.from_points(tips)
    ok = replay(p, lengths, k, th, np.arange(6), ws=ws)
    assert ok.tolist() == [False] * 5 + [True]
    assert ref.check(k, th, np.arange(6))["curvature"].tolist() == ok.tolist()


def test_a_tangent_off_the_cone_is_rejected():
    """spot_welding's configurations on its points, replayed under spot_welding_oriented's
    15-degree cone: exactly those the reference finds off the cone are refused."""
    plain, oriented = builtin("spot_welding"), builtin("spot_welding_oriented")
    x = np.array(DIRECTIONS[0])
    ev = plain.evaluate(x, mode="fast")
    idx = np.flatnonzero(ev.reached)
    k, th = configurations(ev)
    task = ConstrainedTask(oriented.constraints, oriented.workspace)
    ok = replay(oriented, oriented.robot.lengths_of(x), k[idx], th[idx], idx, task)
    cone = of_problem(oriented, x).check(k[idx], th[idx], idx)["cone"]
    assert (~cone).sum() >= 5, "the lie must be there to be caught"
    np.testing.assert_array_equal(ok, cone)


def test_a_centre_line_through_the_bulkhead_is_rejected():
    """through_hatch's targets reached without the bulkhead, replayed with it: every
    certificate the reference finds blocked is refused, every clear one kept."""
    p = builtin("through_hatch")
    x = np.array(DIRECTIONS[1])
    lengths, r = certificates(p, x)  # the plain task: the bulkhead is not looked at
    idx = np.flatnonzero(r.reached)
    clear = of_problem(p, x).check(r.kappa[idx], r.theta[idx], idx)["clearance"]
    assert (~clear).sum() >= 20 and clear.sum() >= 1
    task = ConstrainedTask(p.constraints, p.workspace)
    ok = replay(p, lengths, r.kappa[idx], r.theta[idx], idx, task)
    np.testing.assert_array_equal(ok, clear)


class Spy:
    """Counts what the FK pass recorded and what the task's replay was asked."""

    def __init__(self):
        self.recorded = 0
        self.replayed = 0
        self.calls = 0

    def wrap(self, task):
        fk, rp = task.fk, task.replay

        def spied_fk(lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample):
            before = int((first_hit >= 0).sum())
            fk(lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample)
            self.recorded += int((first_hit >= 0).sum()) - before

        def spied_replay(lengths, kappa, theta, frame0, targets):
            self.calls += 1
            self.replayed += len(targets)
            return rp(lengths, kappa, theta, frame0, targets)

        task.fk, task.replay = spied_fk, spied_replay
        return task


def test_end_to_end_a_kernel_that_skips_the_bulkhead_is_caught_by_the_replay():
    """The FK pass is told there is no obstacle (its cheap check lies), so it records
    certificates through the bulkhead; the replay runs on them and only clear ones count."""
    p = builtin("through_hatch")
    x = np.array(DIRECTIONS[1])
    task = ConstrainedTask(p.constraints, p.workspace)
    task.kernel_args = (*task.kernel_args[:3], False, *task.kernel_args[4:])
    spy = Spy()
    _lengths, r = certificates(p, x, spy.wrap(task))
    idx = np.flatnonzero(r.reached)
    assert spy.calls >= 1 and spy.replayed == spy.recorded  # every recorded one replayed
    assert spy.recorded - idx.size >= 20  # the lies were there, and refused
    assert of_problem(p, x).failures(r.kappa[idx], r.theta[idx], idx) == {}


def test_end_to_end_a_kernel_that_skips_the_cone_is_caught_by_the_replay():
    """mobile_platform's voxels reached along +x within 20 degrees; the FK pass is told to
    ignore the cone."""
    p = builtin("mobile_platform")
    x = np.array(DIRECTIONS[2])
    tc = TaskConstraints(Approach.uniform([1.0, 0.0, 0.0], 20.0, p.workspace.n_targets))
    task = ConstrainedTask(tc, p.workspace)
    task.kernel_args = (False, *task.kernel_args[1:])
    spy = Spy()
    _lengths, r = certificates(p, x, spy.wrap(task))
    idx = np.flatnonzero(r.reached)
    assert spy.calls >= 1 and spy.replayed == spy.recorded
    assert spy.recorded - idx.size >= 100 and idx.size >= 1
    ref = dataclasses.replace(of_problem(p, x), directions=tc.approach.directions, max_angle=20.0)
    assert ref.failures(r.kappa[idx], r.theta[idx], idx) == {}


class WrongCell(PositionTask):
    """An FK pass that hands every target the certificate of a target far from it."""

    def __init__(self, ws):
        far = np.argmax(ws.points @ np.array([1.0, 0.3, 0.1]))
        self.swap = np.argsort(np.linalg.norm(ws.points - ws.points[far], axis=1))

    def fk(self, lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample):
        super().fk(lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample)
        first_hit[:] = first_hit[self.swap]
        self.lied = int((first_hit >= 0).sum())


def test_end_to_end_certificates_for_the_wrong_cell_are_caught_by_the_replay():
    p = builtin("mobile_platform")
    x = np.array(DIRECTIONS[2])
    liar = WrongCell(p.workspace)
    _lengths, r = certificates(p, x, liar)
    idx = np.flatnonzero(r.reached)
    assert liar.lied >= 500
    assert of_problem(p, x).failures(r.kappa[idx], r.theta[idx], idx) == {}
    assert idx.size < 0.05 * p.workspace.n_targets  # nearly every swapped one refused


class Overbent(PositionTask):
    """An FK pass over samples bent 2.5 times harder than the robot can: their tips are
    binned as they land, and their configurations become the certificates."""

    def fk(self, lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample):
        np.multiply(chunk.kappa, 2.5, out=chunk.kappa)  # a streamed chunk: not the cache
        super().fk(lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample)


def test_end_to_end_overbent_certificates_are_caught_by_the_replay():
    p = builtin("mobile_platform")
    x = np.array(DIRECTIONS[2])
    spy = Spy()
    streamed = dataclasses.replace(MODES["paper"], n_samples=300_000, cached=False)
    _lengths, r = certificates(p, x, spy.wrap(Overbent()), settings=streamed)
    idx = np.flatnonzero(r.reached)
    assert spy.recorded >= 500 and spy.recorded - idx.size >= 400
    assert of_problem(p, x).failures(r.kappa[idx], r.theta[idx], idx) == {}
