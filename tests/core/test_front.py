"""Several objectives, one front: non-dominated feasible designs, each certified, the same
for the same seed serially and in a pool."""

from __future__ import annotations

import csv
import itertools
import json
from dataclasses import replace

import numpy as np
import pytest

from core.handoff.sizing import motor_sizing
from core.problem.builtins import builtin
from core.run.front import (
    DEFAULT_FRONT_ALGORITHM,
    FRONT_ALGORITHMS,
    REFERENCE_FRONT_ALGORITHM,
    front_algorithm,
    front_dict,
    front_state,
    knee,
    non_dominated,
    parse_objectives,
    point_view,
    run_front,
)
from core.run.report import design_view

OBJECTIVES = ["total_length", "reach"]


def test_non_dominated_equals_pymoos_first_front():
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    rng = np.random.default_rng(4)
    for _ in range(20):
        F = rng.integers(0, 6, size=(40, 2)).astype(float)  # ties and duplicates on purpose
        ours = non_dominated(F)
        theirs = NonDominatedSorting().do(F, only_non_dominated_front=True)
        # pymoo keeps every copy of a duplicate row; we keep the first of each
        assert {tuple(F[i]) for i in ours} == {tuple(F[i]) for i in theirs}
        assert len(ours) == len({tuple(F[i]) for i in ours})


@pytest.mark.parametrize(("text", "ok"), [
    ("total_length,reach", True), ("total_length,total_min_torque,reach", True),
    ("total_length", False), ("total_length,total_length", False), ("length,reach", False),
])  # fmt: skip
def test_parse_objectives(text, ok):
    if ok:
        assert parse_objectives(text) == text.split(",")
    else:
        with pytest.raises(ValueError, match="give two or three different names of"):
            parse_objectives(text)


@pytest.fixture(scope="module")
def front_run():
    problem = replace(builtin("mobile_platform"), alpha=80.0)
    return run_front(problem, OBJECTIVES, population=12, generations=3, seed=5, workers=1)


def test_the_front_is_feasible_non_dominated_and_certified(front_run):
    r = front_run
    assert len(r.records) == 36 and r.front
    feasible = [i for i, rec in enumerate(r.records) if rec.feasible]
    F = {i: np.array([r.values[i]["total_length"], -r.values[i]["reach"]]) for i in feasible}
    for i in r.front:
        assert r.records[i].feasible and r.records[i].reachability >= 0.80
        assert not any(np.all(F[j] <= F[i]) and np.any(F[j] < F[i]) for j in feasible)
        # the objectives are the design's own: its length and its exact reached count
        rec = r.records[i]
        assert r.values[i]["total_length"] == pytest.approx(sum(rec.x), rel=1e-12)
        ev = r.problem.evaluate(np.asarray(rec.x), mode="fast")
        assert not ev.estimated
        assert ev.reachability == rec.reachability
        assert 100.0 * int(ev.reached.sum()) / r.problem.workspace.n_targets == r.values[i]["reach"]
    # every feasible design off the front is dominated by one on it
    for j in set(feasible) - set(r.front):
        assert any(np.all(F[i] <= F[j]) for i in r.front)


def test_the_same_seed_gives_the_same_front_serially_and_in_a_pool(front_run):
    problem = front_run.problem
    pooled = run_front(problem, OBJECTIVES, population=12, generations=3, seed=5, workers=2)
    assert [rec.x for rec in pooled.records] == [rec.x for rec in front_run.records]
    assert pooled.front == front_run.front
    other = run_front(problem, OBJECTIVES, population=12, generations=3, seed=6, workers=1)
    assert [rec.x for rec in other.records] != [rec.x for rec in front_run.records]


def test_the_default_is_seeded_like_the_reference_and_differs_from_it(front_run):
    """The default front search is not pymoo's NSGA-II at its defaults (the reference a
    front study measures it against), and, like it, one seed gives one front."""
    assert front_run.algorithm == DEFAULT_FRONT_ALGORITHM != REFERENCE_FRONT_ALGORITHM
    assert set(FRONT_ALGORITHMS) >= {DEFAULT_FRONT_ALGORITHM, REFERENCE_FRONT_ALGORITHM}
    problem = front_run.problem
    again = run_front(problem, OBJECTIVES, population=12, generations=3, seed=5, workers=1)
    assert [rec.x for rec in again.records] == [rec.x for rec in front_run.records]
    kw = {"population": 12, "generations": 3, "seed": 5, "workers": 1}
    ref = run_front(problem, OBJECTIVES, algorithm=REFERENCE_FRONT_ALGORITHM, **kw)
    ref_again = run_front(problem, OBJECTIVES, algorithm=REFERENCE_FRONT_ALGORITHM, **kw)
    assert ref.algorithm == REFERENCE_FRONT_ALGORITHM
    assert [rec.x for rec in ref_again.records] == [rec.x for rec in ref.records]
    # the first generation already differs (Latin hypercube against uniform sampling)
    first = slice(0, 12)
    assert [rec.x for rec in ref.records[first]] != [rec.x for rec in front_run.records[first]]
    with pytest.raises(ValueError, match="unknown front algorithm 'nope': one of nsga2"):
        front_algorithm("nope")


def _hv2(F, ref):
    """The 2-D hypervolume of minimised points by the staircase's rectangles."""
    F = sorted(tuple(f) for f in F if f[0] < ref[0] and f[1] < ref[1])
    area, top = 0.0, ref[1]
    for a, b in F:
        if b < top:
            area += (ref[0] - a) * (top - b)
            top = b
    return area


def test_each_generation_scores_its_front_against_one_reference(front_run):
    r = front_run
    hi = r.problem.robot.bounds[1]
    assert r.reference == [float(np.sum(hi)), -80.0]  # longest robot, lowest feasible reach
    hvs = [h["hypervolume"] for h in r.history]
    assert all(b >= a for a, b in itertools.pairwise(hvs))  # the front only improves
    F = [(r.values[i]["total_length"], -r.values[i]["reach"]) for i in r.front]
    assert hvs[-1] == pytest.approx(_hv2(F, r.reference), rel=1e-12)
    d = front_dict(r, certify=False)
    assert d["hypervolume"] == hvs[-1] and d["reference"] == r.reference
    pts = np.array(
        [[p["objectives"]["total_length"], -p["objectives"]["reach"]] for p in d["front"]]
    )
    assert d["knee"] == knee(pts)


def test_the_knee_is_nearest_the_ideal_of_the_scaled_front():
    assert knee(np.array([[0.0, 10.0], [4.0, 4.0], [10.0, 0.0]])) == 1
    # scaled per objective: (2, 90) is 0.2 / 0.9 of the way, (9, 5) 0.9 / 0.05
    assert knee(np.array([[0.0, 100.0], [2.0, 90.0], [9.0, 5.0], [10.0, 0.0]])) == 2
    assert knee(np.array([[1.0, 3.0], [2.0, 3.0]])) == 0  # an equal objective counts nothing
    assert knee(np.zeros((0, 2))) is None


def test_a_saved_front_resumes_to_the_front_of_one_run(front_run):
    """Two generations saved as JSON, then replayed and run on to three: the records, the
    front and the history of one three-generation run, with no design evaluated twice."""
    problem = front_run.problem
    kw = {"population": 12, "seed": 5, "workers": 1}
    first = run_front(problem, OBJECTIVES, generations=2, **kw)
    saved = json.loads(json.dumps(front_state(first), allow_nan=False))
    assert len(saved["history"]) == 2 and len(saved["records"]) == 24
    whole = run_front(problem, OBJECTIVES, generations=3, saved=saved, **kw)
    assert [rec.x for rec in whole.records] == [rec.x for rec in front_run.records]
    assert whole.records[:24] == first.records  # replayed, not evaluated again
    assert whole.front == front_run.front and whole.history == front_run.history
    assert whole.reference == front_run.reference
    with pytest.raises(ValueError, match=r"the saved run is another one \(seed 5\)"):
        run_front(problem, OBJECTIVES, generations=3, saved=saved, population=12, seed=6)
    saved["records"][13]["x"][0] += 1e-9  # a design the seeded search does not ask for
    with pytest.raises(ValueError, match="does not replay at generation 1"):
        run_front(problem, OBJECTIVES, generations=3, saved=saved, **kw)


def test_a_torque_front_saves_its_missed_torques_and_resumes(tmp_path, capsys):
    """spot_welding's length and torque (a design that misses a target has an infinite
    torque, JSON's null in the saved run): optimize --resume after 2 of 3 generations
    writes the front a 3-generation run writes."""
    from api.cli import main

    args = ["optimize", "spot_welding", "--objectives", "total_length,total_min_torque",
            "--population", "8", "--seed", "3", "--workers", "1", "--quiet"]  # fmt: skip
    assert main([*args, "--generations", "3", "--out", str(tmp_path / "whole")]) == 0
    part = tmp_path / "part"
    assert main([*args, "--generations", "2", "--out", str(part)]) == 0
    assert main([*args, "--generations", "3", "--out", str(part), "--resume"]) == 0
    capsys.readouterr()
    a, b = (json.loads((tmp_path / d / "result.json").read_text()) for d in ("whole", "part"))
    for d in (a, b):
        d.pop("wall_seconds")
    assert a == b and len(a["history"]) == 3
    assert main([*args, "--generations", "4", "--seed", "4", "--out", str(part), "--resume"]) == 2
    assert "is another one (seed 3); leave out --resume" in capsys.readouterr().err


def test_optimize_writes_the_front(tmp_path, capsys):
    from api.cli import main

    out = tmp_path / "front"
    code = main(["optimize", "mobile_platform", "--objectives", "total_length,reach",
                 "--alpha", "80", "--population", "12", "--generations", "3", "--seed", "5",
                 "--workers", "1", "--quiet", "--out", str(out)])  # fmt: skip
    said = capsys.readouterr()
    assert code == 0, said.err
    d = json.loads((out / "result.json").read_text())
    assert [o["name"] for o in d["objectives"]] == OBJECTIVES
    assert [o["sense"] for o in d["objectives"]] == ["min", "max"]
    assert d["algorithm"] == DEFAULT_FRONT_ALGORITHM
    lengths = [p["objectives"]["total_length"] for p in d["front"]]
    assert lengths == sorted(lengths)
    for p in d["front"]:
        assert p["feasible"] and p["reachability"] >= 0.8
        assert np.mean(p["reached"]) == p["reachability"]  # the re-evaluated, certified mask
        # each point sized as a single best is: its certified poses' peak torques
        problem = replace(builtin("mobile_platform"), alpha=80.0)
        ev = problem.evaluate(np.asarray(p["x"]), mode="fast")
        assert p["motor_sizing"] == json.loads(json.dumps(motor_sizing(problem, ev)))
        assert len(p["motor_sizing"]["rating"]) == 3
        # its picture: the shared view with its own mask and poses, as a single best's is
        k = d["front"].index(p)
        assert point_view(d, k) == json.loads(json.dumps(design_view(problem, ev, n_poses=2)))
    page = (out / "report.html").read_text()
    # the problem table (a head, 4 rows), the front table (a head, one row per point)
    assert page.count("<tr>") == 1 + 4 + 1 + len(d["front"])
    assert f"{len(d['front'])} non-dominated feasible designs" in page
    assert "http" not in page and page.count("data:image/png;base64,") == 2  # offline
    with (out / "front.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:3] == ["total_length", "reach", "reachability"] and len(rows) == 1 + len(
        lengths
    )
    assert (out / "front.png").stat().st_size > 0 and (out / "design.png").stat().st_size > 0
    assert f"{len(lengths)} non-dominated feasible designs" in said.out
    assert said.err.count("\n") >= len(lengths) + 2  # the heading and one row per design
    # the knee's row is starred, and front.png marks it
    rows = [line for line in said.err.splitlines() if line[:3].strip().isdigit()]
    assert [r[3] for r in rows] == ["*" if k == d["knee"] else " " for k in range(len(rows))]
    assert d["hypervolume"] == d["history"][-1]["hypervolume"] > 0


def test_a_front_state_is_saved_first_last_and_every_few_seconds(front_run, monkeypatch):
    """Five quick generations, SAVE_EVERY_S passing before the third: saved after the
    first, the third and the last."""
    import core.run.front as front

    saved: list[int] = []
    save = front.StateSaver(lambda state: saved.append(len(state["history"])), 5)
    clock = [100.0]
    monkeypatch.setattr(front.time, "monotonic", lambda: clock[0])
    for g in range(1, 6):
        if g == 3:
            clock[0] += front.SAVE_EVERY_S
        save(replace(front_run, history=front_run.history[:1] * g))
    assert saved == [1, 3, 5]
