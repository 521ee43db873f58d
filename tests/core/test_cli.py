"""The crdesign command line, run as a user runs it: the installed entry point, real files."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from pictures import assert_report_pictures

from core.optim import DEFAULT_ALGORITHM
from core.problem.builtins import builtin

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
        (
            "study mobile_platform --objectives total_length,reach --algorithms nsga2,eda".split(),
            "with --objectives, --algorithms takes a comma-separated subset of nsga2, nsga2-lhs",
        ),
        (
            "optimize mobile_platform --objectives length,reach --front-algorithm nope".split(),
            "argument --front-algorithm: invalid choice: 'nope'",
        ),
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
    reached = np.asarray(res["view"]["reached"], dtype=bool)
    feasible = sum(h["best_objective"] is not None for h in res["history"])
    assert_report_pictures(out, int(reached.sum()), int((~reached).sum()), feasible)
    assert res["generations_done"] == 2 and res["evaluations_done"] == 24
    assert res["settings"] == {"algorithm": DEFAULT_ALGORITHM, "population": 12, "generations": 2,
                               "seed": 3, "mode": "fast"}  # fmt: skip
    best = res["best"]
    assert set(best["lengths"]) == {"l_b1", "l_s1", "l_b2", "l_s2", "l_b3", "l_s3", "l_t3"}
    assert best["feasible"] and best["reachability"] >= 0.95 and best["estimated"] is False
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


BRACKET = Path(__file__).parents[2] / "core" / "problem" / "builtins" / "data" / "bracket.yaml"
BRACKET_STL = BRACKET.with_name("bracket_mm.stl")
PLACED = ["--units", "mm", "--rotate", "0,0,90", "--translate", "60,5,-9", "--pitch", "1"]


def in_process(capsys, *args) -> tuple[int, str, str]:
    """crdesign's main() in this process (fast, for the cases a subprocess adds nothing to)."""
    from api.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_workspace_previews_a_cad_part_in_the_robot_frame(tmp_path, capsys):
    png = tmp_path / "preview.png"
    out = crdesign("workspace", str(BRACKET_STL), *PLACED, "--robot", "mobile_platform",
                   "--json", "--out", str(png))  # fmt: skip
    info = json.loads(out.stdout)
    # the plate spans x in [40, 60] (its 200 mm turned onto -x, moved by 60), y in [5, 35]
    assert info["n_targets"] == 1792 and info["bodies"] == 1 and info["kind"] == "mesh"
    assert info["bounds"] == [[40.5, 5.5, -8.5], [59.5, 34.5, 8.5]]
    np.testing.assert_allclose(info["extent"], [20.0, 30.0, 18.0], atol=1e-9)
    assert info["volume"] == pytest.approx(1813.0725, abs=1e-4)  # cm^3: 1813072 mm^3
    assert (info["format"], info["units"]) == ("stl", "mm")
    assert info["placement"]["rotation"] == [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    assert info["base"]["tangent"] == [0, 1, 0] and info["base"]["longest_reach"] == 234.252
    assert info["warnings"] == [] and png.stat().st_size > 20_000
    # the problem file that places the part the same way previews the same targets
    code, text, _ = in_process(capsys, "workspace", str(BRACKET), "--json", "--out", str(png))
    same = json.loads(text)
    assert (code, same["n_targets"], same["bounds"]) == (0, 1792, info["bounds"])
    assert (same["base"], same["format"], same["units"]) == (info["base"], "stl", "mm")
    code, text, _ = in_process(capsys, "workspace", str(BRACKET_STL), *PLACED, "--out", str(png))
    assert "targets    1792 at pitch 1 cm" in text
    assert "bounds     (40.5, 5.5, -8.5) to (59.5, 34.5, 8.5) cm (extent 20 x 30 x 18 cm)" in text
    assert "base       (0, 0, 0), tangent (0, 0, 1): the default pose" in text


def test_workspace_hints_at_wrong_units_and_reach(tmp_path, capsys):
    png = str(tmp_path / "p.png")
    _, text, _ = in_process(capsys, "workspace", str(BRACKET_STL), "--scale", "10", "--pitch",
                            "50", "--json", "--out", png)  # fmt: skip
    assert json.loads(text)["warnings"] == [
        "the part spans 3000 x 2000 x 1800 cm, over 10 m read in cm: if its numbers are in "
        "other units, set units: mm (it then spans 300 x 200 x 180 cm)"
    ]
    _, text, _ = in_process(capsys, "workspace", str(BRACKET_STL), "--units", "mm",
                            "--translate", "1000,0,0", "--robot", "mobile_platform", "--out",
                            png)  # fmt: skip
    assert "warning: no target can be reached: the nearest target is 1002 cm" in text
    code, _, err = in_process(capsys, "workspace", str(BRACKET_STL), "--units", "m", "--out", png)
    assert code == 2
    assert "coordinates must lie within +-10000 cm" in err
    assert "set units: mm (it then spans 30 x 20 x 18 cm)" in err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--units", "km"], "--units: Input should be 'mm', 'cm', 'm' or 'in'"),
        (["--rotate", "0,90"], "--rotate takes 3 comma-separated numbers, got '0,90'"),
        (["--rotation-matrix", "1,0,0,0,1,0,0,0,-1"], "determinant +1"),
        (["--rotate", "0,0,90", "--rotation-matrix", "1,0,0,0,1,0,0,0,1"], "not both"),
        (["--translate", "0,0,1e6"], "--translate.2: Input should be less than or equal"),
        (["--pitch", "0.01"], "pitch must lie in [0.1, 100] cm"),
    ],
)
def test_workspace_refuses_a_bad_placement(tmp_path, capsys, args, message):
    code, _, err = in_process(capsys, "workspace", str(BRACKET_STL), *args)
    assert code == 2 and message in err, err


def test_workspace_of_a_problem_takes_no_placement_options(capsys):
    code, _, err = in_process(capsys, "workspace", "mobile_platform", "--units", "mm")
    assert code == 2 and "are for a mesh or point file" in err


def test_optimize_runs_on_the_cad_part_in_mm_with_a_pose(tmp_path):
    out = tmp_path / "run"
    crdesign("optimize", str(BRACKET), "--population", "8", "--generations", "2",
             "--workers", "1", "--quiet", "--out", str(out))  # fmt: skip
    res = json.loads((out / "result.json").read_text())
    ws = res["problem"]["workspace"]
    assert (ws["n_targets"], ws["bounds"]) == (1792, [[40.5, 5.5, -8.5], [59.5, 34.5, 8.5]])
    view = res["view"]  # what design.png draws: the targets where the placed part is
    assert np.array(view["targets"]).min(axis=0).tolist() == [40.5, 5.5, -8.5]
    assert view["base_tangent"] == [0, 1, 0]
    assert (out / "design.png").stat().st_size > 20_000


def test_optimize_refuses_a_part_out_of_reach_with_the_reason(tmp_path, capsys):
    # the bracket's problem, its part moved 10 m away in the robot frame
    text = BRACKET.read_text().replace("translation: [60, 5, -9]", "translation: [1000, 5, -9]")
    assert text != BRACKET.read_text()
    far = tmp_path / "far.yaml"
    far.write_text(text.replace("file: bracket_mm.stl", f"file: {BRACKET_STL}"))
    code, _, err = in_process(capsys, "optimize", str(far), "--out", str(tmp_path / "run"))
    assert code == 2
    assert "no target can be reached: the nearest target is 980.5 cm from the robot's base" in err
    assert "check the workspace's units and translation" in err
    assert not (tmp_path / "run").exists()


def test_a_vector_option_may_start_with_a_minus_sign(tmp_path):
    """--translate -10,45,-15 is a value, not an unknown option ("expected one argument")."""
    out = tmp_path / "w.png"
    p = crdesign("workspace", "mobile_platform", "--json", "--out", str(out))
    ref = json.loads(p.stdout)
    moved = tmp_path / "moved.png"
    stl = str(BRACKET.with_name("mobile_platform.stl"))
    p = crdesign("workspace", stl, "--translate", "-10,45,-15", "--rotate", "-90,0,0",
                 "--json", "--out", str(moved))  # fmt: skip
    info = json.loads(p.stdout)
    assert info["placement"]["translation"] == [-10.0, 45.0, -15.0]
    assert info["placement"]["rotation"] == [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    assert info["n_targets"] > 0 and ref["n_targets"] > 0


def test_evaluate_defaults_to_the_mode_optimize_reports():
    """The design optimize reports feasible is feasible in evaluate without options (paper
    mode called a 95.6 % design 1.7 %)."""
    p = crdesign("evaluate", "mobile_platform", "--json")
    fast = crdesign("evaluate", "mobile_platform", "--json", "--mode", "fast")
    got, want = json.loads(p.stdout), json.loads(fast.stdout)
    assert got["detail"]["mode"] == "fast"
    for key in ("x", "objective", "reachability", "feasible", "fitness"):
        assert got[key] == want[key], key
    assert "default fast" in crdesign("evaluate", "--help").stdout


def _far_points_problem(tmp_path: Path) -> Path:
    """Ten targets in front of the paper's robot and two 5 m away: at most 10 / 12 = 83.3 %
    can be reached, below alpha 95."""
    near = [[x, 40.0, z] for x in (-10.0, 0.0, 10.0, 20.0, 30.0) for z in (-5.0, 5.0)]
    spec = yaml.safe_load(BRACKET.read_text())
    spec["workspace"] = {"points": [*near, [500.0, 0.0, 0.0], [0.0, 0.0, -500.0]]}
    path = tmp_path / "far.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_optimize_refuses_a_problem_no_design_can_make_feasible(tmp_path, capsys):
    far = _far_points_problem(tmp_path)
    code, _, err = in_process(capsys, "optimize", str(far), "--out", str(tmp_path / "run"))
    assert code == 2
    assert (
        "no design can be feasible: 2 of 12 targets lie farther from the base than the longest "
        "reach of any design (234.3 cm), so at most 83.3 % can be reached, less than alpha "
        "(95 %)" in err
    )
    assert "(--allow-infeasible runs it anyway)" in err
    assert not (tmp_path / "run").exists()


def test_a_run_that_ends_infeasible_exits_1_with_its_best_infeasible_design(tmp_path, capsys):
    far = _far_points_problem(tmp_path)
    out = tmp_path / "run"
    code, _, err = in_process(capsys, "optimize", str(far), "--allow-infeasible", "--population",
                              "6", "--generations", "2", "--workers", "1", "--quiet",
                              "--out", str(out))  # fmt: skip
    assert code == 1
    res = json.loads((out / "result.json").read_text())
    assert res["best"] is None
    best = res["best_infeasible"]
    assert best["feasible"] is False
    reached = np.array(best["reached"], dtype=bool)
    assert best["reachability"] == reached.mean()
    why = best["unreached"]
    assert why["out_of_reach"] == [10, 11]
    assert why["constraints"] == []
    assert sorted(why["out_of_reach"] + why["design"]) == np.flatnonzero(~reached).tolist()
    assert "no feasible design found" in err
    assert f"best infeasible: reachability {100 * best['reachability']:.2f} % (alpha 95 %)" in err
    assert "  2 targets beyond the longest reach of any design" in err
    assert (out / "design.png").stat().st_size > 0


def test_a_slow_kernel_load_is_announced_as_a_compilation(monkeypatch, capsys):
    """A first run compiles the kernels for tens of seconds: it says so at once, naming the
    parts it compiles, instead of sitting at 0 %; a cached load says nothing."""
    import time

    import core.run.warm
    from core.run.cli_common import COMPILE_NOTICE_S, load_kernels

    asked = []

    def cold(objectives, on_compile):
        asked.append(objectives)
        on_compile(["reach", "statics"])
        time.sleep(COMPILE_NOTICE_S + 0.5)

    monkeypatch.setattr(core.run.warm, "warm_up", cold)
    load_kernels(False, ["total_length"])
    err = capsys.readouterr().err
    assert err.startswith(
        "compiling the engine's kernels (reach, statics; side by side): the first run on this "
        "machine does it once"
    )
    assert err.endswith("kernels ready in 2 s\n")
    assert asked == [["total_length"]]
    monkeypatch.setattr(core.run.warm, "warm_up", lambda objectives, on_compile: None)
    load_kernels(False, ["total_length"])
    assert capsys.readouterr().err == ""


def test_a_part_in_mm_read_as_cm_is_named_before_any_pitch_advice(tmp_path, capsys):
    """The units trap: the bracket's mm numbers read as cm make a 3 m part. Its preview with
    the robot says the part is larger than any design reaches and names units: mm; at pitch
    1 the voxel count's refusal names the units before it advises a coarser pitch."""
    png = str(tmp_path / "p.png")
    _, text, _ = in_process(capsys, "workspace", str(BRACKET_STL), "--rotate", "0,0,90",
                            "--translate", "60,5,-9", "--pitch", "3", "--robot",
                            "mobile_platform", "--json", "--out", png)  # fmt: skip
    assert json.loads(text)["warnings"][0] == (
        "the part spans 200 x 300 x 180 cm read in cm, larger than the longest reach of any "
        "design (234.3 cm): if its numbers are in other units, set units: mm (it then spans "
        "20 x 30 x 18 cm)"
    )
    code, _, err = in_process(capsys, "workspace", str(BRACKET_STL), "--pitch", "1", "--out", png)
    assert code == 2
    assert err == (
        "error: too many voxels: 1814080 targets at pitch 1 cm exceed the limit of 500000: if "
        "the file's numbers are in other units, set units: mm (it then spans 30 x 20 x 18 cm); "
        "else use a coarser pitch\n"
    )
    # in mm the same part gives no units warning
    _, text, _ = in_process(capsys, "workspace", str(BRACKET_STL), "--units", "mm", "--rotate",
                            "0,0,90", "--translate", "60,5,-9", "--pitch", "1", "--robot",
                            "mobile_platform", "--json", "--out", png)  # fmt: skip
    assert json.loads(text)["warnings"] == []
