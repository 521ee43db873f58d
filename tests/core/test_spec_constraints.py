"""Problem files with task constraints: approach, points with directions, obstacles, clearance;
and the two built-in problems that carry them."""

import math

import numpy as np
import pydantic
import pytest

from core.constraints import Obstacles
from core.problem.builtins import builtin, constraints
from core.problem.builtins.geometry import through_hatch_bulkhead
from core.spec import ProblemSpec, format_validation_error, load_spec

ROBOT = {"joints": [{"base": 5, "spine": [5, 30], "top": 5, "r_min": 10}]}


def spec(**kw):
    data = {"workspace": {"points": [[0, 0, 30]]}, "robot": ROBOT, **kw}
    return ProblemSpec.model_validate(data)


def errors_of(data):
    with pytest.raises(pydantic.ValidationError) as info:
        ProblemSpec.model_validate({"robot": ROBOT, **data})
    return format_validation_error(info.value)


def test_uniform_approach_and_points_with_directions():
    p = spec(workspace={"points": [[0, 0, 30], [5, 0, 30]], "approach": {
        "direction": [0, 0, 2], "max_angle": 20}}).to_problem()  # fmt: skip
    ap = p.constraints.approach
    np.testing.assert_array_equal(ap.directions, [[0, 0, 1], [0, 0, 1]])
    assert ap.max_angle == 20.0 and p.constraints.obstacles is None
    p = spec(workspace={"points": [[0, 0, 30, 0, 3, 4], [5, 0, 30, 1, 0, 0]], "approach": {
        "max_angle": 5}}).to_problem()  # fmt: skip
    np.testing.assert_allclose(p.constraints.approach.directions, [[0, 0.6, 0.8], [1, 0, 0]])
    np.testing.assert_array_equal(p.workspace.points, [[0, 0, 30], [5, 0, 30]])
    assert spec().to_problem().constraints is None


@pytest.mark.parametrize(
    ("workspace", "expected"),
    [
        ({"points": [[0, 0, 1], [0, 0, 1, 0, 0, 1]]}, "give every point as [x, y, z] or every"),
        ({"points": [[0, 0, 1, 0, 0, 1]]}, "points carry approach directions: give approach"),
        (
            {"points": [[0, 0, 1, 0, 0, 1]], "approach": {"direction": [0, 0, 1], "max_angle": 5}},
            "leave approach.direction out",
        ),
        ({"points": [[0, 0, 1]], "approach": {"max_angle": 5}}, "approach.direction is needed"),
        ({"points": [[0, 0, 1, 0, 0, 0]], "approach": {"max_angle": 5}}, "must be a non-zero"),
        ({"points": [[0, 0, 1]], "approach": {"direction": [0, 0, 1], "max_angle": 0}}, "greater"),
        ({"points": [[0, 0, 1]], "approach": {"direction": [0, 0, 1], "max_angle": 181}}, "less"),
        ({"points": [[0, 0, 1]], "approach": {"direction": [0, 0, 0], "max_angle": 5}}, "non-zero"),
        ({"points": [[0, 0, 1]], "approach": {"direction": [0, 0, 1]}}, "max_angle: Field req"),
        ({"points": [[0, 0, 1]], "approach": {"direction": [0, 0, 1], "max_angle": "5"}}, "valid"),
    ],
)
def test_approach_rejections_name_the_field(workspace, expected):
    assert expected in errors_of({"workspace": workspace})


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        ({"obstacles": [{"box": {"min": [0, 0, 0], "max": [1, 0, 1]}}]}, "max must exceed min"),
        ({"obstacles": [{}]}, "give exactly one of builtin, file, id or box (got none)"),
        ({"obstacles": [{"builtin": "wall"}]}, "unknown built-in obstacle 'wall'"),
        ({"obstacles": [{"box": {"min": [0, 0, 0], "max": [1, 1, 1]}}], "clearance": 0}, "clear"),
        ({"clearance": 200}, "clearance: Input should be less than or equal to 100"),
    ],
)
def test_obstacle_rejections_name_the_field(extra, expected):
    assert expected in errors_of({"workspace": {"points": [[0, 0, 30]]}, **extra})


def test_obstacles_build_and_are_checked_against_the_base(tmp_path):
    box = {"box": {"min": [3, -5, 10], "max": [8, 5, 20]}, "label": "crate"}
    p = spec(obstacles=[box], clearance=2.0).to_problem()
    obs = p.constraints.obstacles
    assert obs.clearance == 2.0 and obs.items[0].label == "crate"
    np.testing.assert_array_equal(obs.items[0].mesh.bounds, [[3, -5, 10], [8, 5, 20]])
    assert spec(obstacles=[box]).to_problem().constraints.obstacles.clearance == 1.0
    with pytest.raises(ValueError, match=r"^obstacles: the robot's base \(0, 0, 0\) lies inside"):
        spec(obstacles=[{"box": {"min": [-1, -1, -1], "max": [1, 1, 1]}}]).to_problem()
    with pytest.raises(ValueError, match=r"^clearance: it needs obstacles"):
        spec(clearance=2.0).to_problem()
    # an STL file next to the spec, by a relative path; refused where paths are
    (tmp_path / "wall.stl").write_bytes(
        __import__("core.problem.builtins.geometry", fromlist=["stl_bytes"]).stl_bytes(
            through_hatch_bulkhead()
        )
    )
    (tmp_path / "p.yaml").write_text(
        "workspace: {points: [[0, 40, 0]]}\nrobot: {joints: [{spine: [5, 50], r_min: 10}], "
        "base_tangent: [0, 1, 0], base_normal: [0, 0, 1]}\nobstacles: [{file: wall.stl}]\n"
        "clearance: 1.5\n"
    )
    loaded = load_spec(tmp_path / "p.yaml")
    obs = loaded.to_problem().constraints.obstacles
    assert obs.items[0].label == "wall.stl" and len(obs.items[0].mesh.faces) == 48
    with pytest.raises(ValueError, match=r"^obstacles.0: file: file paths are not accepted"):
        loaded.to_problem(allow_paths=False)


def test_obstacles_take_the_placement_block(tmp_path):
    from cad_files import obj_text

    from core.problem.builtins import obstacle_mesh

    # a 50 x 100 x 100 mm crate at its own corner, as OBJ; moved 3 cm up the x axis
    crate = trimesh_box([0, 0, 0], [50, 100, 100])
    (tmp_path / "crate.obj").write_bytes(obj_text(crate.vertices, crate.faces))
    placed = {"units": "mm", "rotation": [0, 0, 90], "translation": [13, -5, 10]}
    moved = [[3, -5, 10], [13, 0, 20]]  # x: -10..0 turned onto x, +13; y: 0..5 -5
    p = spec(obstacles=[{"file": str(tmp_path / "crate.obj"), **placed}]).to_problem()
    np.testing.assert_allclose(p.constraints.obstacles.items[0].mesh.bounds, moved, atol=1e-12)
    # a box and a built-in move the same way
    box = {"box": {"min": [0, 0, 0], "max": [5, 10, 10]}, "rotation": [0, 0, 90]}
    p = spec(obstacles=[{**box, "translation": [13, -5, 10]}]).to_problem()
    np.testing.assert_array_equal(p.constraints.obstacles.items[0].mesh.bounds, moved)
    wall = spec(obstacles=[{"builtin": "bulkhead", "translation": [0, 0, 100], "scale": 0.5}])
    got = wall.to_problem().constraints.obstacles.items[0].mesh.bounds
    np.testing.assert_array_equal(got, obstacle_mesh("bulkhead").bounds * 0.5 + [0, 0, 100])
    # an uploaded file by id: the service's files, placed by the block
    wid = "0" * 32
    seen = []

    def files(fid):
        seen.append(fid)
        return obj_text(crate.vertices, crate.faces), "crate.obj"

    p = spec(obstacles=[{"id": wid, **placed}]).to_problem(files=files)
    np.testing.assert_allclose(p.constraints.obstacles.items[0].mesh.bounds, moved, atol=1e-12)
    assert seen == [wid] and p.constraints.obstacles.items[0].label == "crate.obj"
    with pytest.raises(ValueError, match=r"^obstacles.0: id: obstacle id '0{32}' needs the ser"):
        spec(obstacles=[{"id": wid}]).to_problem()
    with pytest.raises(ValueError, match=r"^obstacles.0: p.csv: a CSV point file holds points"):
        spec(obstacles=[{"id": wid}]).to_problem(files=lambda _: (b"1,2,3\n", "p.csv"))


def test_a_point_file_with_directions_gives_the_approach_cone(tmp_path):
    (tmp_path / "welds.csv").write_text("x,y,z,nx,ny,nz\n0,300,0,0,2,0\n50,300,0,0,3,4\n")
    ws = {"file": "welds.csv", "units": "mm", "rotation": [0, 0, 90],
          "approach": {"max_angle": 15}}  # fmt: skip
    p = spec(workspace=ws).to_problem(base_dir=tmp_path)
    np.testing.assert_allclose(p.workspace.points, [[-30, 0, 0], [-30, 5, 0]], atol=1e-12)
    ap = p.constraints.approach  # normalised, turned with the points
    np.testing.assert_allclose(ap.directions, [[-1, 0, 0], [-0.6, 0, 0.8]], atol=1e-15)
    assert ap.max_angle == 15.0
    # the same targets written out in the problem file give the same cone
    same = spec(
        workspace={
            "points": [[0, 30, 0, 0, 1, 0], [5, 30, 0, 0, 0.6, 0.8]],
            "rotation": [0, 0, 90],
            "approach": {"max_angle": 15},
        }
    ).to_problem()
    np.testing.assert_allclose(same.constraints.approach.directions, ap.directions, atol=1e-15)
    # a file without directions needs approach.direction, and says so when it is read
    (tmp_path / "plain.csv").write_text("0,30,0\n")
    plain = spec(workspace={"file": "plain.csv", "approach": {"max_angle": 15}})
    with pytest.raises(ValueError, match=r"^workspace.approach: approach.direction is needed: "
                                         r"this file's targets carry no directions"):  # fmt: skip
        plain.to_problem(base_dir=tmp_path)
    with_dir = {"file": "plain.csv", "approach": {"direction": [0, 1, 0], "max_angle": 15}}
    p = spec(workspace=with_dir).to_problem(base_dir=tmp_path)
    np.testing.assert_array_equal(p.constraints.approach.directions, [[0, 1, 0]])


def test_builtin_constraints_round_trip_through_the_spec():
    for name in ("spot_welding_oriented", "through_hatch"):
        ref = builtin(name).constraints
        spec = ProblemSpec.builtin(name)
        again = ProblemSpec.model_validate_json(spec.model_dump_json(exclude_none=True))
        got = again.to_problem().constraints
        if ref.approach is None:
            assert got.approach is None
        else:
            np.testing.assert_array_equal(got.approach.directions, ref.approach.directions)
            assert got.approach.max_angle == ref.approach.max_angle
        if ref.obstacles is None:
            assert got.obstacles is None
        else:
            assert got.obstacles.clearance == ref.obstacles.clearance
            np.testing.assert_array_equal(
                got.obstacles.distance_field.values, ref.obstacles.distance_field.values
            )


def test_builtin_constraints_can_be_changed_or_dropped():
    base = {"workspace": {"builtin": "through_hatch"}}
    assert ProblemSpec.model_validate({**base, "obstacles": []}).to_problem().constraints is None
    wider = ProblemSpec.model_validate({**base, "clearance": 3.0}).to_problem()
    assert wider.constraints.obstacles.clearance == 3.0
    looser = ProblemSpec.model_validate(
        {"workspace": {"builtin": "spot_welding_oriented", "approach": {"max_angle": 30}}}
    ).to_problem()
    assert looser.constraints.approach.max_angle == 30.0
    np.testing.assert_array_equal(
        looser.constraints.approach.directions,
        constraints("spot_welding_oriented").approach.directions,
    )


# ----------------------------------------------------------------------------- built-ins


def test_spot_welding_oriented_points_the_torch_into_the_panel():
    p, plain = builtin("spot_welding_oriented"), builtin("spot_welding")
    np.testing.assert_array_equal(p.workspace.points, plain.workspace.points)
    assert (p.objective, p.alpha, p.robot) == (plain.objective, plain.alpha, plain.robot)
    ap = p.constraints.approach
    assert ap.max_angle == 15.0
    d = ap.directions[0]
    np.testing.assert_array_equal(ap.directions, np.tile(d, (32, 1)))
    pts = p.workspace.points
    # normal to the panel's plane, pointing from the robot's side into the panel
    np.testing.assert_allclose((pts - pts[0]) @ d, 0.0, atol=1e-9)
    assert np.dot(np.array(p.robot.base_position) - pts[0], d) < 0
    np.testing.assert_allclose(d, [-0.98083, 0.0, 0.19487], atol=1e-5)


def test_through_hatch_binds_the_unconstrained_optimum():
    """The compartment lies behind a bulkhead with a 16 cm hatch. A design that reaches 95 %
    of it without the bulkhead (found by an unconstrained run) reaches none through it."""
    p = builtin("through_hatch")
    obs: Obstacles = p.constraints.obstacles
    assert obs.clearance == 1.5 and p.workspace.n_targets == 320
    assert np.all(obs.distances(p.workspace.points) >= obs.clearance)
    free_best = [5.9, 15.9, 9.2, 15.0, 6.1, 19.8, 36.6]
    free = ProblemSpec.model_validate(
        {"workspace": {"builtin": "through_hatch"}, "obstacles": []}
    ).to_problem()
    assert free.evaluate(free_best, mode="fast").reachability >= 0.95
    assert p.evaluate(free_best, mode="fast").reachability < 0.5
    assert p.evaluate(p.default_design, mode="fast").reachability >= 0.95
    assert math.isclose(sum(p.default_design), 124.0)


def test_readme_constraint_example_is_valid(tmp_path):
    """The README's task-constraint fragment, with a robot and its fixture.stl, builds."""
    import re
    from pathlib import Path

    import yaml

    from core.problem.builtins.geometry import stl_bytes
    from core.spec import ProblemSpec

    readme = (Path(__file__).parents[2] / "README.md").read_text()
    block = next(b for b in re.findall(r"```yaml\n(.*?)```", readme, re.S) if "clearance" in b)
    data = yaml.safe_load(block)
    data["robot"] = {"joints": [{"base": 5, "spine": [5, 40], "top": 10, "r_min": 10}]}
    fixture = trimesh_box((60, 40, -5), (70, 50, 5))
    (tmp_path / "fixture.stl").write_bytes(stl_bytes(fixture))
    spec = ProblemSpec.model_validate(data)
    p = spec.to_problem(base_dir=tmp_path)
    assert p.constraints.approach.max_angle == 10.0
    assert [o.label for o in p.constraints.obstacles.items] == ["post", "fixture.stl"]
    assert p.constraints.obstacles.clearance == 1.5


def trimesh_box(lo, hi):
    import trimesh

    lo, hi = np.array(lo, float), np.array(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    return mesh
