"""A joint count as a design variable: the range expanded into one problem per count, one
run per count, and the summary that compares them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from core.run import LocalEvaluator, Run, Settings, run_local
from core.run.counts import summary
from core.spec.counts import BUILTINS, count_specs, expand

JOINT = {"base": [4, 30], "spine": [2.173, 26.076], "r_min": 8.3}


def _problem(count) -> dict:
    joints = {"count": count, "joint": dict(JOINT), "last": {"top": [36, 60]}}
    robot = {"base_tangent": [0, 1, 0], "base_normal": [0, 0, 1], "joints": joints}
    return {"name": "frustum", "workspace": {"builtin": "mobile_platform"}, "robot": robot}


def test_a_range_expands_into_one_problem_per_count():
    specs = expand(_problem([2, 4]))
    assert list(specs) == [2, 3, 4]
    for n, spec in specs.items():
        robot = spec.to_problem().robot
        assert spec.name == f"frustum-{n}j"
        assert robot.m == n
        assert robot.r_min == (8.3,) * n
        # every joint's base and spine are free; only the last has a (free) top
        names = [f"l_{p}{j}" for j in range(1, n + 1) for p in "bs"] + [f"l_t{n}"]
        assert sorted(robot.names) == sorted(names)
        assert robot.upper[robot.names.index(f"l_t{n}")] == 60.0


def test_the_builtin_covers_two_to_five_joints():
    specs = count_specs("mobile_platform_joints")
    assert specs is not None and list(specs) == [2, 3, 4, 5]
    assert BUILTINS["mobile_platform_joints"].is_file()
    assert {s.to_problem().workspace.n_targets for s in specs.values()} == {1758}


@pytest.mark.parametrize(
    ("count", "message"),
    [([0, 3], r"1 <= fewest <= most <= 12"), ([4, 2], r"1 <= fewest"), ([1, 13], r"<= 12")],
)
def test_a_bad_range_is_refused(count, message):
    with pytest.raises(ValueError, match=message):
        expand(_problem(count))


def test_a_malformed_range_names_its_fields():
    data = _problem(["2", 3])
    data["robot"]["joints"]["lastt"] = {}
    with pytest.raises(ValueError) as info:
        expand(data)
    assert str(info.value) == (
        "robot.joints.count.0: Input should be a valid integer\n"
        "robot.joints.lastt: Extra inputs are not permitted"
    )


def test_a_bad_joint_is_refused_with_its_count_and_field():
    data = _problem([2, 3])
    data["robot"]["joints"]["joint"]["r_min"] = -1
    with pytest.raises(ValueError, match=r"with 2 joints:\nrobot.joints.0.r_min: Input should"):
        expand(data)


def test_an_ordinary_problem_file_is_not_a_range(tmp_path):
    data = _problem([2, 3])
    data["robot"]["joints"] = [JOINT | {"top": [36, 60]}]
    path = tmp_path / "one.yaml"
    path.write_text(yaml.safe_dump(data))
    assert count_specs(str(path)) is None
    assert count_specs("mobile_platform") is None


def _result(objective, reach=1.0, evaluations=10):
    best = None if objective is None else {"objective": objective, "reachability": reach,
                                           "lengths": {"l_b1": 1.0}, "x": [1.0]}  # fmt: skip
    return {"problem": {"name": "x", "objective": "total_length", "unit": "cm", "alpha": 95},
            "best": best, "evaluations_done": evaluations, "wall_seconds": 1.5}  # fmt: skip


def test_the_summary_picks_the_lowest_feasible_best_and_the_fewer_joints_on_a_tie():
    s = summary("x", {2: _result(None), 3: _result(90.0), 4: _result(85.0), 5: _result(85.0)})
    assert s["best"]["joints"] == 4
    assert s["best"]["result"] == "joints-4/result.json"
    assert [r["best"] is not None for r in s["by_joints"]] == [False, True, True, True]
    best = {"joints": 4, "objective": 85.0, "reachability": 1.0, "lengths": {"l_b1": 1.0},
            "x": [1.0], "result": "joints-4/result.json"}  # fmt: skip
    assert s["best"] == best
    assert s["evaluations_done"] == 40 and s["wall_seconds"] == 6.0
    assert summary("x", {2: _result(None)})["best"] is None


def test_optimize_runs_every_count_and_each_equals_its_own_run(tmp_path, capsys):
    from api.cli import main

    path = tmp_path / "frustum.yaml"
    path.write_text(yaml.safe_dump(_problem([2, 3])))
    out = tmp_path / "run"
    code = main(["optimize", str(path), "--population", "6", "--generations", "2",
                 "--seed", "3", "--workers", "1", "--quiet", "--out", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 0, err
    s = json.loads((out / "result.json").read_text())
    assert s["joint_counts"] == [2, 3]
    assert (out / "joint_counts.png").stat().st_size > 0
    bests = {}
    for n, spec in expand(_problem([2, 3])).items():
        res = json.loads((out / f"joints-{n}" / "result.json").read_text())
        # the count's report is the run of that count's problem with the same seed
        problem = spec.to_problem()
        settings = Settings.for_problem(spec, population=6, generations=2, seed=3)
        with LocalEvaluator(problem, settings.mode, workers=1) as ev:
            run = run_local(Run(problem, settings), ev)
        best = run.best_so_far()
        assert (res["best"] is None) == (best is None)
        if best is not None:
            assert res["best"]["x"] == best.x and res["best"]["objective"] == best.objective
            bests[n] = best.objective
    row = {r["joints"]: r for r in s["by_joints"]}
    assert {n: row[n]["best"]["objective"] for n in bests} == bests
    if bests:
        n = min(bests, key=lambda k: (bests[k], k))
        assert s["best"]["joints"] == n and s["best"]["objective"] == bests[n]
    assert f"best: {s['best']['joints']} joints" in err
    assert Path(out / f"joints-{s['best']['joints']}" / "design.png").stat().st_size > 0
