"""Motor sizing and the pose table of a design (core.handoff)."""

from __future__ import annotations

import csv
import dataclasses
from functools import cache

import numpy as np
import pytest

from core.handoff import motor_sizing, pose_rows, worst_case_torques, write_poses_csv
from core.kinematics import base_frame, forward_from
from core.problem import Problem
from core.problem.builtins import builtin
from core.reachability import in_target
from core.torque.statics import tip_and_torques
from core.workspace import from_points


@cache
def mobile():
    p = builtin("mobile_platform")
    return p, p.evaluate(np.array(p.default_design), mode="fast")


@cache
def welding():
    """spot_welding (total_min_torque) on its first 6 targets, to keep the torque IK short."""
    ref = builtin("spot_welding")
    ws = from_points(ref.workspace.points[:6], ref.workspace.pitch)
    p = dataclasses.replace(ref, workspace=ws, constraints=None)
    assert isinstance(p, Problem) and p.objective == "total_min_torque"
    return p, p.evaluate(np.array(p.default_design), mode="fast")


def test_worst_case_closed_form_one_joint():
    # base 2, spine 10, top 3 cm straight out: payload 1 kg at 15 cm, joint 1 kg at 7.5 cm
    tau = worst_case_torques([[2.0, 10.0, 3.0]], [1.0], 1.0, (0, 0, -9.81))
    assert tau == pytest.approx([0.01 * 9.81 * (15.0 + 7.5)], rel=1e-14)


def test_worst_case_is_the_statics_of_the_straight_horizontal_arm():
    lengths = np.array([[4.0, 20.0, 0.0], [5.0, 15.0, 0.0], [6.0, 12.0, 40.0]])
    masses = np.array([1.5, 1.0, 0.5])
    frame0 = base_frame((1.0, 2.0, 3.0), (1.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # horizontal
    _, tau = tip_and_torques(lengths, np.zeros(3), np.zeros(3), frame0, 2.0, masses)
    bound = worst_case_torques(lengths, masses, 2.0, (0.0, 0.0, -9.81))
    assert np.linalg.norm(tau, axis=1) == pytest.approx(bound, rel=1e-12)
    # and no configuration exceeds it, from any base pose
    rng = np.random.default_rng(7)
    kap = rng.uniform(-0.1, 0.1, (2000, 3))
    th = rng.uniform(0, 2 * np.pi, (2000, 3))
    for tangent in ((0, 0, 1), (1, 1, 0), (0.3, -0.2, -1)):
        f = base_frame((0, 0, 0), tangent, (0, 1, 0) if tangent[1] == 0 else (1, 0, 0))
        _, taus = tip_and_torques(lengths, kap, th, f, 2.0, masses)
        assert np.all(np.linalg.norm(taus, axis=-1) <= bound * (1 + 1e-12))


def test_certified_peaks_are_the_statics_at_the_certificates():
    p, ev = mobile()
    s = motor_sizing(p, ev)
    ids = np.flatnonzero(ev.reached)
    lengths = p.robot.lengths_of(ev.x)
    _, taus = tip_and_torques(lengths, ev.detail.kappa[ids], ev.detail.theta[ids], p.robot.frame0)
    mags = np.linalg.norm(taus, axis=-1)
    assert s["certified"]["peak"] == pytest.approx(mags.max(axis=0).tolist(), rel=1e-12)
    assert s["certified"]["target"] == ids[mags.argmax(axis=0)].tolist()
    assert s["rating"] == s["certified"]["peak"]
    assert np.all(np.array(s["rating"]) <= np.array(s["worst_case"]))
    assert "least_torque" not in s  # total_length has no torque configurations


def test_torque_objective_totals_agree_with_the_objective():
    p, ev = welding()
    assert ev.feasible and ev.reached.all()
    lt = motor_sizing(p, ev)["least_torque"]
    # each target's sum_i |tau_i| is the objective's cost of that target; they sum to it
    cost = np.array(ev.torque["cost"])
    assert lt["targets"] == list(range(6))
    assert lt["total"] == pytest.approx(cost.tolist(), rel=1e-12, abs=1e-12)
    assert sum(lt["total"]) == pytest.approx(ev.objective, rel=1e-12)
    assert lt["objective"] == ev.objective


@pytest.mark.parametrize("which", ["mobile", "welding"])
def test_pose_rows_replay_through_the_forward_kinematics(which, tmp_path):
    p, ev = mobile() if which == "mobile" else welding()
    table = pose_rows(p, ev)
    cols = table["columns"]
    rows = table["rows"]
    assert len(rows) == p.workspace.n_targets
    assert [r[0] for r in rows] == list(range(len(rows)))
    m = p.robot.m
    col = {c: i for i, c in enumerate(cols)}
    reached = [r for r in rows if r[col["reached"]] and r[col["kappa_1"]] is not None]
    assert len(reached) == int(ev.reached.sum())
    arr = np.array([r[1:] for r in reached], dtype=float)
    get = lambda names: arr[:, [col[n] - 1 for n in names]]  # noqa: E731
    kap = get([f"kappa_{i + 1}" for i in range(m)])
    th = get([f"theta_{i + 1}" for i in range(m)])
    lengths = p.robot.lengths_of(ev.x)
    tips = forward_from(lengths, kap, th, p.robot.frame0)
    assert np.abs(tips - get(["tip_x", "tip_y", "tip_z"])).max() <= 1e-9
    ids = np.array([r[0] for r in reached])
    assert in_target(p.workspace, tips, ids, p.epsilon).all()
    assert get(["x", "y", "z"]) == pytest.approx(p.workspace.points[ids])
    err = np.linalg.norm(tips - p.workspace.points[ids], axis=1)
    assert get(["tip_error"])[:, 0] == pytest.approx(err, abs=1e-12)
    _, taus = tip_and_torques(lengths, kap, th, p.robot.frame0)
    assert get([f"torque_{i + 1}" for i in range(m)]) == pytest.approx(
        np.linalg.norm(taus, axis=-1), rel=1e-12
    )
    # poses.csv holds the same numbers, to the last bit
    path = write_poses_csv(table, tmp_path / "poses.csv")
    with path.open() as fh:
        lines = list(csv.reader(fh))
    assert lines[0] == cols
    first = reached[0]
    back = lines[1 + first[0]]
    assert [float(v) for v in back[5:]] == first[5:]


def test_sensitivity_at_the_alpha_boundary_matches_direct_evaluations():
    """A design with one length cut (by bisection, to 0.01 cm) to where its reachability
    meets alpha: the table's rows are direct evaluations of the moved designs."""
    from core.handoff.sensitivity import LENGTH_STEP, sensitivity

    p, _ = mobile()
    x = np.array(p.default_design)

    def with_length(i: int, v: float) -> np.ndarray:
        return np.r_[x[:i], v, x[i + 1 :]]

    def feasible(i: int, v: float) -> bool:
        return p.evaluate(with_length(i, v), mode="fast").feasible

    # the first length whose lower bound loses alpha
    i = next(i for i in range(p.n_var) if not feasible(i, p.robot.lower[i]))
    lo, hi = p.robot.lower[i], x[i]
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if feasible(i, mid) else (mid, hi)
    design = with_length(i, hi)
    name = p.robot.names[i]
    s = sensitivity(p, design)
    base = p.evaluate(design, mode="fast")
    assert s["feasible"] and s["reachability"] == base.reachability
    rows = {r["change"]: r for r in s["rows"]}
    assert len(rows) == 2 * p.n_var + 2
    shorter = rows[f"{name} -1 mm"]
    direct = p.evaluate(with_length(i, hi - LENGTH_STEP), mode="fast")
    assert shorter["reachability"] == direct.reachability
    assert shorter["delta"] == direct.reachability - base.reachability < 0
    assert shorter["feasible"] is direct.feasible is False  # 1 mm shorter misses alpha
    longer = p.evaluate(with_length(i, hi + LENGTH_STEP), mode="fast")
    assert rows[f"{name} +1 mm"]["reachability"] == longer.reachability
    # the bend radius rows: every r_min scaled
    robot = dataclasses.replace(p.robot, r_min=tuple(1.005 * r for r in p.robot.r_min))
    wider = dataclasses.replace(p, robot=robot).evaluate(design, mode="fast")
    assert rows["r_min +0.5 %"]["reachability"] == wider.reachability
