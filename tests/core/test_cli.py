"""The crdesign command line, run as a user runs it: the installed entry point, real files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from core.problems import builtin

# the console script pyproject.toml installs next to this interpreter (./dev installs it)
CRDESIGN = Path(sys.executable).with_name("crdesign")


def crdesign(*args, check=True):
    assert CRDESIGN.is_file(), f"{CRDESIGN} is missing: install the project (./dev test does)"
    proc = subprocess.run([CRDESIGN, *args], capture_output=True, text=True, timeout=600)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stderr)
    return proc


def test_evaluate_json_matches_in_process_evaluation():
    out = crdesign("evaluate", "mobile_platform", "--mode", "fast", "--json", "--mask")
    d = json.loads(out.stdout)
    p = builtin("mobile_platform")
    ev = p.evaluate(np.array(p.default_design), mode="fast")
    assert d["objective"] == ev.objective == 140.0
    assert d["reachability"] == ev.reachability
    assert d["reached"] == ev.reached.astype(int).tolist()


def test_evaluate_text_reports_the_design():
    out = crdesign("evaluate", "deep_sea_mining", "--x", "10,25,10,20,10,20,45", "--mode", "fast")
    assert "deep_sea_mining (789 targets, mesh, pitch 3.0 cm)" in out.stdout
    assert "objective    140.000 cm (total_length)" in out.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["evaluate", "moon"], "moon"),
        (["evaluate", "mobile_platform", "--x", "1,2"], "design must have 7 lengths"),
        (["evaluate", "mobile_platform", "--x", "a,b"], "--x must be comma-separated numbers"),
        (["optimize", "mobile_platform", "--population", "1"], "population must be at least 2"),
        (["optimize", "spot_welding", "--algorithm", "eda-select"], "select generation needs"),
        (["study", "mobile_platform", "--algorithms", "eda,pso"], "--algorithms takes"),
    ],
)
def test_bad_input_exits_2_with_a_message(args, message):
    proc = crdesign(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr


def test_optimize_writes_the_report_and_resumes(tmp_path):
    out = tmp_path / "run"
    args = ["optimize", "mobile_platform", "--population", "12", "--seed", "3", "--out", str(out),
            "--workers", "1", "--quiet"]  # fmt: skip
    proc = crdesign(*args, "--generations", "2")
    assert f"report written to {out}/" in proc.stdout
    for name in ("result.json", "history.csv", "convergence.png", "design.png"):
        assert (out / name).stat().st_size > 0, name
    res = json.loads((out / "result.json").read_text())
    assert res["generations_done"] == 2 and res["evaluations_done"] == 24
    assert res["settings"] == {"algorithm": "eda", "population": 12, "generations": 2, "seed": 3,
                               "mode": "fast"}  # fmt: skip
    best = res["best"]
    assert set(best["lengths"]) == {"l_b1", "l_s1", "l_b2", "l_s2", "l_b3", "l_s3", "l_t3"}
    assert best["feasible"] and best["reachability"] >= 0.95
    assert len(best["reached"]) == 1758 and sum(best["reached"]) / 1758 == best["reachability"]
    assert (out / "history.csv").read_text().count("\n") == 3  # header + 2 generations
    # resume to 3 generations equals a straight 3-generation run
    crdesign(*args, "--generations", "3", "--resume")
    straight = tmp_path / "straight"
    crdesign(*[a if a != str(out) else str(straight) for a in args], "--generations", "3")
    a = json.loads((out / "result.json").read_text())
    b = json.loads((straight / "result.json").read_text())
    assert a["best"] == b["best"]
    strip = [{k: v for k, v in h.items() if k != "eval_seconds"} for h in a["history"]]
    assert strip == [{k: v for k, v in h.items() if k != "eval_seconds"} for h in b["history"]]


def test_readme_problem_file_example_runs(tmp_path):
    """The YAML example in the README is a valid problem file (with its STL beside it)."""
    import re
    from pathlib import Path

    import trimesh

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    example = re.search(r"```yaml\n(.*?)```", readme, re.S).group(1)
    (tmp_path / "problem.yaml").write_text(example)
    box = trimesh.creation.box(extents=(20.0, 12.0, 20.0))
    box.apply_translation((0.0, 60.0, 0.0))
    box.export(tmp_path / "target.stl")
    out = crdesign("evaluate", str(tmp_path / "problem.yaml"), "--mode", "fast")
    assert "two_joint_reacher" in out.stdout and "l_t2" in out.stdout


@pytest.mark.parametrize("name", ["through_hatch", "spot_welding_oriented"])
def test_optimize_constrained_builtins_end_to_end(tmp_path, name):
    """crdesign optimize on the two built-ins with task constraints: the report carries the
    constraints, every reached target's tip direction (and its approach angle, within the
    cone), and the obstacles and directions for the 3D views."""
    out = tmp_path / name
    crdesign("optimize", name, "--population", "6", "--generations", "2", "--workers", "1",
             "--quiet", "--out", str(out))  # fmt: skip
    res = json.loads((out / "result.json").read_text())
    assert (out / "design.png").stat().st_size > 0
    best, view, cons = res["best"], res["view"], res["problem"]["constraints"]
    assert best is not None, "no feasible design in two generations"
    reached = np.array(best["reached"], dtype=bool)
    tips = best["tip_direction"]
    assert [t is not None for t in tips] == reached.tolist()
    assert all(abs(np.linalg.norm(t) - 1) < 1e-6 for t in tips if t is not None)
    if name == "through_hatch":
        assert cons["clearance"] == 1.5 and cons["obstacles"][0]["label"] == "bulkhead"
        assert len(view["obstacles"]) == 1 and len(view["obstacles"][0]["faces"]) == 48
        assert view["directions"] is None and "approach_angle" not in best
    else:
        assert cons["approach"] == {"max_angle": 15.0, "n_targets": 32}
        assert max(a for a in best["approach_angle"] if a is not None) <= 15.0
        assert len(view["directions"]) == 32 and view["obstacles"] == []
