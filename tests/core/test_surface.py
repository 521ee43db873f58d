"""Surface workspaces: targets sampled on a real STEP part's faces, with outward normals, face
selection, determinism, the approach from the normals and a short run on them."""

from __future__ import annotations

import json

import numpy as np
import pydantic
import pytest
import trimesh
from cad_files import step_text
from reference_replay import of_problem, winding_numbers

from core.spec import ProblemSpec, format_validation_error
from core.workspace import from_surface, read_file

ROBOT = {"joints": [{"base": 5, "spine": [19, 22], "top": 5, "r_min": 10}]}


@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    """A 100 x 60 x 5 mm plate as a STEP part (its own unit mm), read as placed at z = 30."""
    path = tmp_path_factory.mktemp("cad") / "plate.step"
    path.write_text(step_text(trimesh.creation.box(extents=(100.0, 60.0, 5.0)), "mm"))
    return path


def placed(path, **kw):
    from core.workspace import Placement

    return read_file(path, Placement(translation=(0.0, 0.0, 30.0)), **kw)


def test_surface_targets_lie_on_the_part_with_outward_unit_normals(plate):
    geometry = placed(plate)
    ws, normals = from_surface(geometry, 0.5)
    mesh = geometry.mesh
    size = float(np.ptp(mesh.vertices, axis=0).max())
    assert size == pytest.approx(10.0)
    assert ws.kind == "points" and 250 <= ws.n_targets <= 400  # 136 cm^2 at 0.5 cm
    _, distance, _ = trimesh.proximity.closest_point_naive(mesh, ws.points)
    assert distance.max() < 1e-6 * size
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)
    # out of the part: a step along the normal leaves it, a step against it enters it (the
    # reference's winding numbers: 1 inside, 0 outside)
    np.testing.assert_allclose(winding_numbers(mesh, ws.points + 0.01 * normals), 0.0, atol=1e-6)
    np.testing.assert_allclose(winding_numbers(mesh, ws.points - 0.01 * normals), 1.0, atol=1e-6)
    # the spacing holds: no two targets closer, and the surface is filled up to it
    gaps = np.linalg.norm(ws.points[:, None] - ws.points[None], axis=2)
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() >= 0.5 and np.median(gaps.min(axis=1)) < 0.75


def test_a_normal_cone_keeps_only_the_top_face(plate):
    ws, normals = from_surface(placed(plate), 1.0, normal=(0, 0, 1), max_angle=30)
    np.testing.assert_allclose(normals, np.tile([0.0, 0.0, 1.0], (ws.n_targets, 1)), atol=1e-12)
    np.testing.assert_allclose(ws.points[:, 2], 30.25, atol=1e-9)
    assert 25 <= ws.n_targets <= 60  # 60 cm^2 at spacing 1
    # and a box: the top face's half with x > 0
    half, hn = from_surface(placed(plate), 1.0, normal=(0, 0, 1), max_angle=30,
                            box=[[0, -10, 25], [10, 10, 35]])  # fmt: skip
    assert half.points[:, 0].min() >= 0 and 10 <= half.n_targets < ws.n_targets
    np.testing.assert_allclose(hn[:, 2], 1.0)


def test_the_same_spec_gives_the_same_targets(plate):
    a, na = from_surface(placed(plate), 1.0, seed=3)
    b, nb = from_surface(placed(plate), 1.0, seed=3)
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(na, nb)
    c, _ = from_surface(placed(plate), 1.0, seed=4)
    assert c.points.shape != a.points.shape or not np.array_equal(c.points, a.points)


def test_selections_that_keep_nothing_say_which_filter(plate):
    off = r"within 10 degrees of normal \(0.7071, 0, 0.7071\) \(the closest is 45 degrees"
    with pytest.raises(ValueError, match=r"no face of the part has its outward normal " + off):
        from_surface(placed(plate), 1.0, normal=(1, 0, 1), max_angle=10)
    with pytest.raises(ValueError, match=r"faces.box \(20, 20, 20\) to \(30, 30, 30\) cm meets "
                                         r"none of the 12 faces of the part"):  # fmt: skip
        from_surface(placed(plate), 1.0, box=[[20, 20, 20], [30, 30, 30]])
    with pytest.raises(ValueError, match=r"about 8,160 targets at spacing 0.1 cm on 136 cm\^2 of "
                       r"faces, more than the limit of 1000; use a larger spacing \(at least "
                       r"0.286 cm\)"):  # fmt: skip
        from_surface(placed(plate), 0.1, max_points=1000)


def problem(plate, approach=None, **surface):
    ws = {"file": str(plate), "translation": [0, 0, 30],
          "surface": {"spacing": 1.0, "faces": {"normal": [0, 0, -1], "max_angle": 30},
                      **surface}}  # fmt: skip
    if approach is not None:
        ws["approach"] = approach
    return ProblemSpec.model_validate({"name": "underside", "robot": ROBOT, "workspace": ws})


def test_approach_from_normals_points_into_the_part(plate):
    p = problem(plate, {"from_normals": True, "max_angle": 20}).to_problem(check_reach=False)
    ap = p.constraints.approach
    assert ap.max_angle == 20.0 and ap.n_targets == p.workspace.n_targets > 0
    # the underside's outward normal is -z: the tool arrives travelling +z, into the part
    np.testing.assert_allclose(ap.directions, np.tile([0, 0, 1.0], (ap.n_targets, 1)))
    np.testing.assert_allclose(p.workspace.points[:, 2], 29.75, atol=1e-9)


def spec_errors(workspace):
    with pytest.raises(pydantic.ValidationError) as info:
        ProblemSpec.model_validate({"robot": ROBOT, "workspace": workspace})
    return format_validation_error(info.value)


@pytest.mark.parametrize(
    ("workspace", "expected"),
    [
        ({"points": [[0, 0, 30]], "surface": {"spacing": 1}},
         "surface samples a mesh file's faces: give workspace.file (or an uploaded id) with "
         "it, not points"),
        ({"file": "p.step", "approach": {"from_normals": True, "max_angle": 15}},
         "approach.from_normals takes each target's face normal: it needs surface targets"),
        ({"file": "p.step", "surface": {"spacing": 1}, "approach": {"max_angle": 15}},
         "approach.direction or approach.from_normals is needed"),
        ({"file": "p.step", "surface": {"spacing": 1},
          "approach": {"from_normals": True, "direction": [0, 0, 1], "max_angle": 15}},
         "give approach.direction or approach.from_normals, not both"),
        ({"file": "p.step", "surface": {"spacing": 0.01}}, "spacing"),
        ({"file": "p.step", "surface": {"spacing": 1, "faces": {"normal": [0, 0, 1]}}},
         "faces: give normal and max_angle together"),
        ({"file": "p.step", "surface": {"spacing": 1, "faces": {"box": [[0, 0, 0], [1, -1, 1]]}}},
         "faces.box: the second corner must exceed the first"),
    ],
)  # fmt: skip
def test_surface_spec_rejections_name_the_problem(workspace, expected):
    assert expected in spec_errors(workspace)


def test_a_point_file_has_no_surface(tmp_path):
    (tmp_path / "pts.csv").write_text("0,0,30\n")
    spec = ProblemSpec.model_validate(
        {"robot": ROBOT, "workspace": {"file": "pts.csv", "surface": {"spacing": 1}}}
    )
    with pytest.raises(ValueError, match=r"^workspace: surface: \S*pts.csv is a point file, not"):
        spec.to_problem(base_dir=tmp_path, check_reach=False)


def test_a_short_run_on_surface_targets_is_feasible_and_its_certificates_replay(
    plate, tmp_path, capsys
):
    from api.cli import main

    spec = problem(plate, {"from_normals": True, "max_angle": 30}).model_dump(
        mode="json", exclude_unset=True
    )
    (tmp_path / "surface.json").write_text(json.dumps(spec))
    out = tmp_path / "run"
    code = main(["optimize", str(tmp_path / "surface.json"), "--population", "6",
                 "--generations", "2", "--workers", "1", "--mode", "fast", "--quiet",
                 "--out", str(out)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    res = json.loads((out / "result.json").read_text())
    best = res["best"]
    assert best is not None and best["feasible"], "no feasible design in two generations"
    assert res["problem"]["constraints"]["approach"]["max_angle"] == 30.0
    p = ProblemSpec.model_validate(spec).to_problem()
    x = np.array(best["x"])
    ev = p.evaluate(x, mode="fast")
    reached = np.flatnonzero(ev.reached)
    assert reached.size >= 0.95 * p.workspace.n_targets
    ref = of_problem(p, x)
    assert ref.failures(ev.detail.kappa[reached], ev.detail.theta[reached], reached) == {}
    assert max(a for a in best["approach_angle"] if a is not None) <= 30.0


def test_crdesign_workspace_previews_surface_targets(plate, tmp_path, capsys):
    from api.cli import main

    png = tmp_path / "plate.png"
    args = ["workspace", str(plate), "--surface-spacing", "1", "--surface-normal", "0,0,1",
            "--surface-max-angle", "30", "--translate", "0,0,30", "--out", str(png),
            "--json"]  # fmt: skip
    assert main(args) == 0
    info = json.loads(capsys.readouterr().out)
    top, _ = from_surface(placed(plate), 1.0, normal=(0, 0, 1), max_angle=30)
    assert (info["n_targets"], info["surface_spacing"]) == (top.n_targets, 1.0)
    assert info["bounds"][0][2] == pytest.approx(30.25, abs=1e-6) and png.stat().st_size > 0
    assert main(args[:-1]) == 0
    assert f"{top.n_targets} on the surface, spacing 1 cm" in capsys.readouterr().out
    # a cone that no face fits, and options without --surface-spacing, are refused
    assert main([*args[:4], "--surface-normal", "-1,0,-1", "--surface-max-angle", "10"]) == 2
    assert "within 10 degrees of normal (-0.7071, 0, -0.7071)" in capsys.readouterr().err
    assert main(["workspace", str(plate), "--surface-max-angle", "10"]) == 2
    assert "need --surface-spacing" in capsys.readouterr().err


def test_the_readme_surface_example_runs_on_the_plate(plate, tmp_path):
    import re
    from pathlib import Path

    import yaml

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    block = re.search(r"#### Targets on a part's surface.*?```yaml\n(.*?)```", readme, re.S)
    data = yaml.safe_load(block.group(1))
    (tmp_path / "plate.step").write_bytes(plate.read_bytes())
    p = ProblemSpec.model_validate({**data, "robot": ROBOT}).to_problem(base_dir=tmp_path)
    np.testing.assert_allclose(p.workspace.points[:, 2], 29.75, atol=1e-6)  # the underside
    assert p.workspace.n_targets > 20 and p.constraints.approach.max_angle == 15.0
    np.testing.assert_allclose(p.constraints.approach.directions[:, 2], 1.0)
