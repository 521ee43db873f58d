"""Problem files: spec models, YAML/JSON loading, built-in round trips and every rejection."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import get_args

import numpy as np
import pydantic
import pytest
import trimesh

from core.optim import DEFAULT_ALGORITHM
from core.problem import OBJECTIVES, Robot
from core.problem.builtins import GENERATIONS, NAMES, builtin
from core.run import Settings
from core.spec import (
    LengthSpec,
    Objective,
    ProblemSpec,
    RobotSpec,
    WorkspaceSpec,
    format_validation_error,
    load_spec,
    problem_from_arg,
)
from core.workspace import Placement, Workspace

CUSTOM_YAML = """\
name: two_joint
workspace:
  points:
    - [10, 0, 30]
    - [0, 10, 35.5]
    - [-5, -5, 40]
  pitch: 2
robot:
  joints:
    - base: [4, 30]          # free
      spine: {bounds: [2.5, 30]}
      top: 1.5               # fixed
      r_min: 10
      mass: 0.5
    - spine: [2, 25]
      top: {value: 0}
      r_min: 8.3
  base_position: [1, 2, 3]
  base_tangent: [0, 0, 2]
  base_normal: [1, 0, 0]
  payload: 0.25
  gravity: [0, 0, -9.81]
objective: total_min_torque
alpha: 100
sigma: 0.5
epsilon: 0.5
seed: 7
population: 40
generations: 5
"""

EXPECTED_ROBOT = Robot(
    lengths=((0.0, 0.0, 1.5), (0.0, 0.0, 0.0)),
    free=((0, 0), (0, 1), (1, 1)),
    lower=(4.0, 2.5, 2.0),
    upper=(30.0, 30.0, 25.0),
    r_min=(10.0, 8.3),
    base_position=(1.0, 2.0, 3.0),
    base_tangent=(0.0, 0.0, 2.0),
    base_normal=(1.0, 0.0, 0.0),
    payload=0.25,
    joint_masses=(0.5, 1.0),
    gravity=(0.0, 0.0, -9.81),
)

POINTS = {"points": [[0.0, 0.0, 10.0]]}
WID = "0123456789abcdef0123456789abcdef"  # a workspace id as the service makes them
JOINT = {"spine": [1, 10], "r_min": 5}


def valid(**change) -> dict:
    """A minimal valid spec as a dict, with top-level fields replaced."""
    spec: dict = {"workspace": dict(POINTS), "robot": {"joints": [dict(JOINT)]}}
    spec.update(change)
    return spec


def robot(**change) -> dict:
    r: dict = {"joints": [dict(JOINT)]}
    r.update(change)
    return r


def errors_of(data: dict) -> str:
    with pytest.raises(pydantic.ValidationError) as info:
        ProblemSpec.model_validate(data)
    return format_validation_error(info.value)


# ----------------------------------------------------------------------------- built-ins


@pytest.mark.parametrize("name", NAMES)
def test_builtin_spec_round_trips_to_the_builtin_problem(name):
    ref = builtin(name)
    spec = ProblemSpec.builtin(name)
    p = spec.to_problem()
    assert p.robot == ref.robot
    np.testing.assert_array_equal(p.workspace.points, ref.workspace.points)
    assert (p.objective, p.alpha, p.sigma) == (ref.objective, ref.alpha, ref.sigma)
    assert (p.name, p.seed, p.epsilon) == (ref.name, ref.seed, ref.epsilon)
    assert p.default_design == ref.default_design
    run = Settings.for_problem(spec)
    assert (run.generations, run.population) == (GENERATIONS[name], 100)
    # and through JSON, as the API will see it
    again = ProblemSpec.model_validate_json(spec.model_dump_json(exclude_none=True))
    assert again == spec


def test_builtin_free_order_is_the_papers_design_vector():
    spec = ProblemSpec.builtin("mobile_platform")
    assert spec.robot is not None
    assert spec.robot.names == ["l_b1", "l_s1", "l_b2", "l_s2", "l_b3", "l_s3", "l_t3"]


def test_builtin_workspace_alone_inherits_robot_objective_alpha_and_generations():
    spec = ProblemSpec.model_validate({"workspace": {"builtin": "spot_welding"}})
    p = spec.to_problem()
    ref = builtin("spot_welding")
    assert p.robot == ref.robot
    assert (p.objective, p.alpha) == ("total_min_torque", 100.0)
    assert Settings.for_problem(spec).generations == 30
    assert p.default_design == ref.default_design
    assert p.name == "custom"


def test_builtin_workspace_at_another_pitch_is_revoxelised():
    spec = ProblemSpec.model_validate({"workspace": {"builtin": "deep_sea_mining", "pitch": 6}})
    ws = spec.to_problem().workspace
    assert ws.pitch == 6.0
    assert 0 < ws.n_targets < builtin("deep_sea_mining").workspace.n_targets


def test_unknown_builtin_spec_name():
    with pytest.raises(ValueError, match="mobile_platform"):
        ProblemSpec.builtin("moon")


def test_objective_literal_matches_problem_objectives():
    assert get_args(Objective) == tuple(OBJECTIVES)


# ----------------------------------------------------------------------------- files


def test_yaml_file_with_custom_robot_and_points(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(CUSTOM_YAML)
    spec = load_spec(path)
    p = spec.to_problem()
    assert p.robot == EXPECTED_ROBOT
    assert p.robot.names == ["l_b1", "l_s1", "l_s2"]
    np.testing.assert_array_equal(p.workspace.points, [[10, 0, 30], [0, 10, 35.5], [-5, -5, 40]])
    assert p.workspace.kind == "points" and p.workspace.pitch == 2.0
    assert (p.name, p.objective, p.alpha, p.sigma, p.epsilon) == (
        "two_joint",
        "total_min_torque",
        100.0,
        0.5,
        0.5,
    )
    run = Settings.for_problem(spec)
    assert (p.seed, run.population, run.generations) == (7, 40, 5)
    assert p.default_design == (17.0, 16.25, 13.5)  # middle of the bounds
    np.testing.assert_array_equal(p.robot.lengths_of([5, 6, 7]), [[5, 6, 1.5], [0, 7, 0]])


def test_custom_defaults(tmp_path):
    path = tmp_path / "p.yml"
    path.write_text("workspace: {points: [[0, 0, 10]]}\nrobot: {joints: [{spine: [1, 9]}]}\n")
    with pytest.raises(pydantic.ValidationError) as info:
        load_spec(path)  # r_min is required
    assert "robot.joints.0.r_min: Field required" in format_validation_error(info.value)
    path.write_text(
        "workspace: {points: [[0, 0, 10]]}\nrobot: {joints: [{spine: [1, 9], r_min: 3}]}\n"
    )
    spec = load_spec(path)
    p = spec.to_problem()
    assert (p.name, p.objective, p.alpha, p.sigma, p.epsilon, p.seed) == (
        "custom",
        "total_length",
        95.0,
        0.33,
        1.0,
        0,
    )
    run = Settings.for_problem(spec)
    assert (run.generations, run.population, run.algorithm, run.mode) == (
        20, 100, DEFAULT_ALGORITHM, "fast",
    )  # fmt: skip
    assert p.robot.lengths == ((0.0, 0.0, 0.0),)
    assert p.robot.joint_masses == (1.0,) and p.robot.payload == 1.0
    assert p.robot.base_tangent == (0.0, 0.0, 1.0)


def test_stl_path_relative_to_the_spec_file(tmp_path, monkeypatch):
    sub = tmp_path / "specs" / "meshes"
    sub.mkdir(parents=True)
    trimesh.creation.box(extents=(9.0, 6.0, 3.0)).export(sub / "box.stl")
    path = tmp_path / "specs" / "p.yaml"
    path.write_text(
        "workspace: {stl: meshes/box.stl, pitch: 3}\n"
        "robot: {joints: [{spine: [1, 9], top: [0, 20], r_min: 3}]}\n"
    )
    monkeypatch.chdir(tmp_path)  # the spec's directory, not the working directory, counts
    p = load_spec(path).to_problem()
    assert p.workspace.kind == "mesh"
    assert p.workspace.n_targets == 3 * 2 * 1
    # the same relative path without a base directory is looked up from the cwd and fails
    bare = ProblemSpec.model_validate(json.loads(json.dumps(load_spec(path).model_dump())))
    with pytest.raises(ValueError, match=r"workspace\.stl: cannot read STL file"):
        bare.to_problem()
    assert bare.to_problem(base_dir=tmp_path / "specs").workspace.n_targets == 6
    with pytest.raises(ValueError, match="file paths are not accepted"):
        load_spec(path).to_problem(allow_paths=False)


def test_json_file(tmp_path):
    path = tmp_path / "p.json"
    data = {
        "name": "j",
        "workspace": {"points": [[0, 0, 10], [1, 0, 10]]},
        "robot": {
            "joints": [
                {"base": 2, "spine": {"bounds": [1, 9]}, "r_min": 3},
                {"spine": [1, 9], "top": [5, 6], "r_min": 3, "mass": 0},
            ],
            "base_tangent": [1, 0, 0],
            "base_normal": [0, 1, 0],
        },
        "default_design": [5, 5, 5.5],
    }
    path.write_text(json.dumps(data))
    p = load_spec(path).to_problem()
    assert p.robot.free == ((0, 1), (1, 1), (1, 2))
    assert p.robot.lengths == ((2.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert p.robot.joint_masses == (1.0, 0.0)
    assert p.default_design == (5.0, 5.0, 5.5)
    assert p.workspace.n_targets == 2


def test_problem_from_arg(tmp_path):
    assert problem_from_arg("spot_welding").robot == builtin("spot_welding").robot
    path = tmp_path / "p.yaml"
    path.write_text(CUSTOM_YAML)
    assert problem_from_arg(str(path)).robot == EXPECTED_ROBOT
    with pytest.raises(ValueError, match="mobile_platform, deep_sea_mining, spot_welding"):
        problem_from_arg("moon")
    with pytest.raises(ValueError, match="unknown problem"):
        problem_from_arg(str(tmp_path / "missing.yaml"))
    path.write_text(CUSTOM_YAML.replace("r_min: 10", "r_min: 0"))
    with pytest.raises(ValueError, match=r"robot\.joints\.0\.r_min: Input should be greater"):
        problem_from_arg(str(path))


def test_workspace_id_needs_the_service():
    spec = ProblemSpec.model_validate(valid(workspace={"id": WID, "pitch": 2}))
    with pytest.raises(ValueError, match=f"workspace id '{WID}' needs the service"):
        spec.to_problem()
    seen = []

    def resolver(ws_id: str, pitch: float, placement: Placement) -> tuple[Workspace, None]:
        seen.append((ws_id, pitch, placement))
        return Workspace.from_points([[0, 0, 5]], pitch=pitch), None

    assert spec.to_problem(resolver).workspace.n_targets == 1
    # the id's file is placed by the block: here as it is
    assert seen == [(WID, 2.0, Placement())]
    placed = ProblemSpec.model_validate(
        valid(workspace={"id": WID, "units": "mm", "rotation": [0, 0, 90]})
    )
    placed.to_problem(resolver)
    assert seen[-1] == (WID, 3.0, Placement.from_euler([0, 0, 90], units="mm"))


def test_max_targets_cap():
    spec = ProblemSpec.model_validate(valid(workspace={"points": [[0, 0, 1], [0, 0, 2]]}))
    assert spec.to_problem(max_targets=2).workspace.n_targets == 2
    with pytest.raises(ValueError, match="too many points"):
        spec.to_problem(max_targets=1)
    with pytest.raises(ValueError, match="more than the limit of 10"):
        ProblemSpec.builtin("deep_sea_mining").to_problem(max_targets=10)


def test_length_shorthand_and_object_forms_agree():
    assert LengthSpec.model_validate(3) == LengthSpec(value=3.0)
    assert LengthSpec.model_validate([1, 2]) == LengthSpec(bounds=(1.0, 2.0))
    assert LengthSpec.model_validate({"bounds": [1, 2]}).free


def test_json_schema_is_generated():
    schema = ProblemSpec.model_json_schema()
    assert schema["additionalProperties"] is False
    assert schema["properties"]["alpha"]["anyOf"][0] == {
        "exclusiveMinimum": 0,
        "maximum": 100,
        "type": "number",
    }
    length = schema["$defs"]["LengthSpec"]
    assert [b.get("type") for b in length["anyOf"]] == ["number", "array", "object"]
    assert schema["$defs"]["WorkspaceSpec"]["properties"]["builtin"]["enum"] == list(NAMES)


def test_models_are_frozen():
    spec = ProblemSpec.model_validate(valid())
    with pytest.raises(pydantic.ValidationError):
        spec.seed = 3


# ----------------------------------------------------------------------------- rejections


@pytest.mark.parametrize(
    "data, expected",
    [
        (valid(colour="red"), "colour: Extra inputs are not permitted"),
        (
            valid(robot=robot(joints=[dict(JOINT, stiffness=1)])),
            "robot.joints.0.stiffness: Extra inputs are not permitted",
        ),
        (
            valid(workspace=dict(POINTS, mesh="a.stl")),
            "workspace.mesh: Extra inputs are not permitted",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine={"bounds": [1, 2], "lo": 1})])),
            "robot.joints.0.spine.lo: Extra inputs are not permitted",
        ),
        (valid(sigma=math.nan), "sigma: Input should be a finite number"),
        (valid(alpha=math.inf), "alpha: Input should be a finite number"),
        (
            valid(workspace={"points": [[0, 0, math.nan]]}),
            "workspace.points.0.2: Input should be a finite number",
        ),
        (
            valid(robot=robot(base_position=[0, -math.inf, 0])),
            "robot.base_position.1: Input should be a finite number",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine=[1, math.inf])])),
            "robot.joints.0.spine.bounds.1: Input should be a finite number",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, base=math.nan)])),
            "robot.joints.0.base.value: Input should be a finite number",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine=[30, 20])])),
            "robot.joints.0.spine.bounds: lower bound 30 > upper bound 20",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine=[-1, 20])])),
            "robot.joints.0.spine.bounds.0: Input should be greater than or equal to 0",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, top=-2)])),
            "robot.joints.0.top.value: Input should be greater than or equal to 0",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine={"value": 1, "bounds": [1, 2]})])),
            "robot.joints.0.spine: give exactly one of value (fixed) or bounds (free)",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine=[1, 2, 3])])),
            "robot.joints.0.spine.bounds: Tuple should have at most 2 items",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, spine="long")])),
            "robot.joints.0.spine: a length must be a number",
        ),
        (valid(alpha=0), "alpha: Input should be greater than 0"),
        (valid(alpha=101), "alpha: Input should be less than or equal to 100"),
        (valid(alpha=True), "alpha: Input should be a valid number"),
        (valid(sigma=-1), "sigma: Input should be greater than or equal to 0"),
        (valid(epsilon=0), "epsilon: Input should be greater than or equal to 0.001"),
        (valid(seed=-1), "seed: Input should be greater than or equal to 0"),
        (valid(population=1), "population: Input should be greater than or equal to 2"),
        (valid(generations=0), "generations: Input should be greater than or equal to 1"),
        (valid(objective="speed"), "objective: Input should be 'total_length'"),
        (
            valid(robot=robot(joints=[dict(JOINT, r_min=0)])),
            "robot.joints.0.r_min: Input should be greater than or equal to 0.1",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, mass=-1)])),
            "robot.joints.0.mass: Input should be greater than or equal to 0",
        ),
        (valid(robot=robot(payload=-1)), "robot.payload: Input should be greater than or equal"),
        (valid(robot=robot(joints=[])), "robot.joints: List should have at least 1 item"),
        (
            valid(robot=robot(joints=[dict(JOINT)] * 13)),
            "robot.joints: List should have at most 12 items",
        ),
        (
            valid(robot=robot(joints=[{"spine": 3, "r_min": 5}])),
            "robot: the robot needs at least one free length",
        ),
        (valid(robot=robot(base_tangent=[0, 0, 0])), "robot.base_tangent: must be a non-zero"),
        (valid(robot=robot(base_normal=[0, 0, 0])), "robot.base_normal: must be a non-zero"),
        (
            valid(robot=robot(base_tangent=[0, 0, 1], base_normal=[0, 0, -3])),
            "robot.base_normal: base_normal must not be parallel to base_tangent",
        ),
        (
            valid(robot=robot(base_tangent=[1, 0, 0])),  # default normal (1, 0, 0)
            "robot.base_normal: base_normal must not be parallel to base_tangent",
        ),
        (valid(robot=robot(gravity=[0, 0])), "robot.gravity.2: Field required"),
        (
            valid(workspace={"points": [[0, 0, 1]], "builtin": "spot_welding"}),
            "workspace: give exactly one of builtin, file, points or id (got builtin and points)",
        ),
        (valid(workspace={}), "workspace: give exactly one of builtin, file, points or id (got no"),
        (valid(workspace={"pitch": 2}), "workspace: give exactly one"),
        (valid(workspace={"points": []}), "workspace.points: List should have at least 1 item"),
        (valid(workspace={"points": [[0, 0]]}), "workspace.points.0: a point is [x, y, z] or"),
        (
            valid(workspace=dict(POINTS, pitch=0)),
            "workspace.pitch: Input should be greater than or equal to 0.1",
        ),
        (
            valid(workspace={"builtin": "moon"}),
            "workspace.builtin: unknown built-in workspace 'moon'; choose one of mobile_platform",
        ),
        (
            {"workspace": dict(POINTS)},
            "robot: a robot is required unless workspace.builtin names a built-in problem",
        ),
        ({"robot": robot()}, "workspace: Field required"),
        (valid(default_design=[1, 2]), "default_design: default_design has 2 lengths"),
        (valid(default_design=[50]), "default_design: l_s1 = 50 lies outside [1, 10]"),
    ],
)
def test_rejections_name_the_field(data, expected):
    assert expected in errors_of(data)


def test_several_errors_one_line_each():
    text = errors_of(valid(alpha=0, seed=-1, robot=robot(joints=[dict(JOINT, r_min=0)])))
    assert text.splitlines() == [
        "robot.joints.0.r_min: Input should be greater than or equal to 0.1",
        "alpha: Input should be greater than 0",
        "seed: Input should be greater than or equal to 0",
    ]


def test_model_constructors_validate_too():
    with pytest.raises(pydantic.ValidationError):
        WorkspaceSpec(points=[(0.0, 0.0, 1.0)], id="x")
    with pytest.raises(pydantic.ValidationError):
        RobotSpec.model_validate({"joints": [{"spine": [2, 1], "r_min": 1}]})


def test_nan_and_inf_in_yaml_and_json_files(tmp_path):
    y = tmp_path / "p.yaml"
    y.write_text(
        "workspace: {points: [[0, 0, .nan]]}\n"  # YAML's NaN
        "robot: {joints: [{spine: [1, 9], r_min: 3}]}\n"
    )
    with pytest.raises(pydantic.ValidationError) as info:
        load_spec(y)
    assert "workspace.points.0.2: Input should be a finite number" in format_validation_error(
        info.value
    )
    j = tmp_path / "p.json"
    j.write_text('{"workspace": {"points": [[0, 0, 1]]}, "alpha": Infinity, "robot": ' + "{}}")
    with pytest.raises(pydantic.ValidationError) as info:
        load_spec(j)
    text = format_validation_error(info.value)
    assert "alpha: Input should be a finite number" in text
    assert "robot.joints: Field required" in text


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("bad.yaml", "workspace: {points: [[0, 0, 1]]\nrobot: [", "invalid YAML"),
        ("bad.json", '{"workspace": ', "invalid JSON at line 1"),
        ("empty.yaml", "# nothing\n", "is empty"),
        ("list.yaml", "- a\n- b\n", "must hold a mapping"),
    ],
)
def test_bad_files(tmp_path, name, text, message):
    bad = tmp_path / name
    bad.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_spec(bad)


def test_a_missing_file_and_an_unknown_suffix(tmp_path):
    with pytest.raises(ValueError, match="problem file not found"):
        load_spec(tmp_path / "missing.yaml")
    other = tmp_path / "spec.txt"  # unknown suffix: read as YAML (JSON is YAML too)
    other.write_text(json.dumps(valid()))
    assert load_spec(other).robot is not None


def test_spec_path_accepts_str_and_path(tmp_path: Path):
    path = tmp_path / "p.yaml"
    path.write_text(CUSTOM_YAML)
    assert load_spec(str(path)) == load_spec(path)


# ----------------------------------------------------------------------------- hostile input


@pytest.mark.parametrize(
    ("data", "expected"),
    [
        # the reproductions: each is refused with the field's name
        (
            valid(robot=robot(joints=[dict(JOINT, spine=[1e307, 1e308])])),
            "robot.joints.0.spine.bounds.0: Input should be less than or equal to 1000",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, r_min=1e-300)])),
            "robot.joints.0.r_min: Input should be greater than or equal to 0.1",
        ),
        (
            valid(robot=robot(base_position=[1e308, 0, 0])),
            "robot.base_position.0: Input should be less than or equal to 10000",
        ),
        (
            valid(robot=robot(gravity=[0, 0, -1e308])),
            "robot.gravity.2: Input should be greater than or equal to -100",
        ),
        (valid(robot=robot(payload=1e308)), "robot.payload: Input should be less than or equal"),
        (
            valid(workspace=dict(POINTS, pitch=1e-300)),
            "workspace.pitch: Input should be greater than or equal to 0.1",
        ),
        (
            valid(workspace={"builtin": "spot_welding", "pitch": 1e-300}),
            "workspace.pitch: Input should be greater than or equal to 0.1",
        ),
        (
            valid(workspace={"points": [[0, 0, 0], [1e4, 1e4, 1e4 + 1]]}),
            "workspace.points.1.2: Input should be less than or equal to 10000",
        ),
        (valid(population="8"), "population: Input should be a valid integer"),
        (valid(population=8.0), "population: Input should be a valid integer"),
        (valid(seed="1"), "seed: Input should be a valid integer"),
        (valid(alpha="95"), "alpha: Input should be a valid number"),
        (
            valid(robot=robot(joints=[dict(JOINT, spine=["1", 10])])),
            "robot.joints.0.spine.bounds.0: Input should be a valid number",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, top="8")])),
            "robot.joints.0.top: a length must be a number",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, top=1000.5)])),
            "robot.joints.0.top.value: Input should be less than or equal to 1000",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, mass=1001)])),
            "robot.joints.0.mass: Input should be less than or equal to 1000",
        ),
        (
            valid(robot=robot(joints=[dict(JOINT, r_min=10_001)])),
            "robot.joints.0.r_min: Input should be less than or equal to 10000",
        ),
        (valid(robot=robot(base_tangent=[1e-300, 0, 0])), "robot.base_tangent: must be a non-"),
        (
            valid(robot=robot(base_normal=[1e308, 0, 0])),
            "robot.base_normal.0: Input should be less than or equal to 1000000",
        ),
        (valid(sigma=1e308), "sigma: Input should be less than or equal to 1000000"),
        (valid(epsilon=1e-9), "epsilon: Input should be greater than or equal to 0.001"),
        (valid(workspace=dict(POINTS, pitch=101)), "workspace.pitch: Input should be less than"),
        (valid(workspace={"id": "0123:events"}), "workspace.id: String should match pattern"),
        (valid(workspace=dict(POINTS, pitch="3")), "workspace.pitch: Input should be a valid"),
    ],
)
def test_physical_ranges_and_strict_types(data, expected):
    assert errors_of(data).splitlines()[0].startswith(expected), errors_of(data)


@pytest.mark.parametrize(
    ("workspace", "expected"),
    [
        (
            {"points": [[0, 0, 0], [1e4, 1e4, 1e4]], "pitch": 0.1},
            "workspace.points: grid too large: the seeding grid of these points at pitch 0.1 cm",
        ),
        ({"builtin": "spot_welding", "pitch": 0.1}, "workspace.builtin: grid too large"),
        ({"builtin": "mobile_platform", "pitch": 0.1}, "workspace.builtin: grid too large"),
    ],
)
def test_grids_over_the_cell_cap_are_refused_before_anything_is_allocated(workspace, expected):
    spec = ProblemSpec.model_validate({**valid(workspace=workspace)})
    t0 = time.perf_counter()
    with pytest.raises(ValueError) as info:
        spec.to_problem()
    assert str(info.value).startswith(expected), info.value
    assert time.perf_counter() - t0 < 1.0


def test_yaml_reads_exponents_as_numbers_and_quoted_numbers_stay_strings(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(CUSTOM_YAML.replace("top: 1.5", "top: 15e-1").replace("pitch: 2", "pitch: 2E0"))
    assert problem_from_arg(str(path)).robot == EXPECTED_ROBOT
    path.write_text(CUSTOM_YAML.replace("population: 40", 'population: "40"'))
    with pytest.raises(ValueError, match="population: Input should be a valid integer"):
        problem_from_arg(str(path))
    path.write_text(CUSTOM_YAML.replace("alpha: 100", "alpha: yes"))
    with pytest.raises(ValueError, match="alpha: Input should be a valid number"):
        problem_from_arg(str(path))


def test_json_schema_documents_the_ranges():
    schema = ProblemSpec.model_json_schema()
    defs = schema["$defs"]
    joint = defs["JointSpec"]["properties"]
    assert (joint["r_min"]["minimum"], joint["r_min"]["maximum"]) == (0.1, 10_000)
    assert joint["mass"]["maximum"] == 1000
    length = defs["LengthSpec"]["anyOf"]
    assert length[0] == {"type": "number", "minimum": 0, "maximum": 1000,
                         "description": "fixed length, cm"}  # fmt: skip
    pitch = defs["WorkspaceSpec"]["properties"]["pitch"]
    assert (pitch["minimum"], pitch["maximum"]) == (0.1, 100)
    assert "20,000,000 cells" in pitch["description"]
    gravity = defs["RobotSpec"]["properties"]["gravity"]["prefixItems"]
    assert all((g["minimum"], g["maximum"]) == (-100, 100) for g in gravity)


# ----------------------------------------------------------------------------- placement


def test_the_placement_block_places_points_scale_rotate_translate():
    long = robot(joints=[{"spine": [1, 30], "top": 30, "r_min": 5}])
    points = [[100.0, 0.0, 0.0], [0.0, 0.0, 50.0]]
    block = {"units": "mm", "scale": 2.0, "rotation": [0, 0, 90], "translation": [1, 2, 3]}
    spec = ProblemSpec.model_validate(valid(robot=long, workspace={"points": points, **block}))
    pts = spec.to_problem().workspace.points
    # 100 mm -> 10 cm -> x2 = 20 cm along x -> turned to +y -> moved by (1, 2, 3)
    np.testing.assert_array_equal(pts, [[1.0, 22.0, 3.0], [1.0, 2.0, 13.0]])
    block["rotation"] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]  # the same turn as a matrix
    same = ProblemSpec.model_validate(valid(robot=long, workspace={"points": points, **block}))
    np.testing.assert_array_equal(same.to_problem().workspace.points, pts)


def test_a_mesh_file_in_mm_with_a_pose(tmp_path):
    from cad_files import obj_text

    from core.problem.builtins import DATA
    from core.workspace import from_stl

    mesh = trimesh.load(DATA / "mobile_platform.stl", process=True)
    # the frustum in mm, turned -90 degrees about z and moved, as CAD would hand it over
    r = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    (tmp_path / "frustum_mm.obj").write_bytes(obj_text(10 * mesh.vertices @ r.T + 500, mesh.faces))
    (tmp_path / "p.yaml").write_text(
        "workspace:\n  file: frustum_mm.obj\n  units: mm\n  rotation: [0, 0, 90]\n"
        "  translation: [50, -50, -50]\nrobot:\n  base_tangent: [0, 1, 0]\n  base_normal: "
        "[0, 0, 1]\n  joints:\n    - {spine: [2, 30], top: [36, 60], r_min: 10}\n"
    )
    ws = load_spec(tmp_path / "p.yaml").to_problem().workspace
    ref = from_stl(DATA / "mobile_platform.stl")
    np.testing.assert_array_equal(ws.index, ref.index)
    np.testing.assert_allclose(ws.points, ref.points, atol=1e-9)
    # the older name of the field reads the same file
    (tmp_path / "q.yaml").write_text((tmp_path / "p.yaml").read_text().replace("file:", "stl:"))
    np.testing.assert_array_equal(load_spec(tmp_path / "q.yaml").to_problem().workspace.index,
                                  ref.index)  # fmt: skip


def test_a_builtin_workspace_can_be_moved():
    moved = ProblemSpec.model_validate({"workspace": {"builtin": "mobile_platform",
                                                      "translation": [0, 0, 10]}})  # fmt: skip
    ref = builtin("mobile_platform").workspace
    np.testing.assert_array_equal(moved.to_problem().workspace.points,
                                  ref.points + np.array([0.0, 0.0, 10.0]))  # fmt: skip


@pytest.mark.parametrize(
    ("workspace", "expected"),
    [
        (dict(POINTS, units="km"), "workspace.units: Input should be 'mm', 'cm', 'm' or 'in'"),
        (dict(POINTS, scale=0), "workspace.scale: Input should be greater than or equal to 0.0000"),
        (dict(POINTS, scale="2"), "workspace.scale: Input should be a valid number"),
        (dict(POINTS, scale=True), "workspace.scale: Input should be a valid number"),
        (dict(POINTS, rotation=[0, 0, 400]), "workspace.rotation.euler.2: Input should be less"),
        (dict(POINTS, rotation=[0, "90", 0]), "workspace.rotation.euler.1: Input should be a val"),
        (dict(POINTS, rotation="90"), "workspace.rotation: rotation must be 3 Euler angles"),
        (
            dict(POINTS, rotation=[[1, 0, 0], [0, 1, 0], [0, 0, -1]]),
            "workspace.rotation: rotation must be a rotation matrix with determinant +1",
        ),
        (
            dict(POINTS, rotation=[[1, 0, 0], [0, 0.9, 0], [0, 0, 1]]),
            "workspace.rotation: rotation must be a rotation matrix: its columns must be",
        ),
        (
            dict(POINTS, rotation=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]),
            "workspace.rotation.matrix.2.2: Input should be less than or equal to 1.000001",
        ),
        (
            dict(POINTS, translation=[0, 0, 1e5]),
            "workspace.translation.2: Input should be less than or equal to 10000",
        ),
        (
            {"file": "a.obj", "stl": "b.stl"},
            "workspace: give exactly one of builtin, file, points or id (got file and stl)",
        ),
    ],
)
def test_placement_fields_are_strict_and_named(workspace, expected):
    assert errors_of(valid(workspace=workspace)).splitlines()[0].startswith(expected), errors_of(
        valid(workspace=workspace)
    )


def test_a_placed_point_outside_the_coordinate_range_is_refused():
    spec = ProblemSpec.model_validate(valid(workspace=dict(POINTS, units="m", scale=200.0)))
    with pytest.raises(ValueError, match=r"workspace.points: point coordinates must lie within"):
        spec.to_problem()


def test_a_problem_that_can_reach_no_target_is_refused_with_the_reason():
    # the robot is at most 10 + 30 = 40 cm long; the point is 500 cm away (5 m in mm)
    far = valid(workspace={"points": [[0, 0, 5000]], "units": "mm"},
                robot=robot(joints=[{"spine": [1, 10], "top": 30, "r_min": 5}]))  # fmt: skip
    with pytest.raises(ValueError, match=r"no target can be reached: the nearest target is 500 "
                                         r"cm from the robot's base at \(0, 0, 0\), farther than "
                                         r"the longest reach of any design, 40 cm"):  # fmt: skip
        ProblemSpec.model_validate(far).to_problem()
    # within reach of the longest design (plus the IK tolerance): accepted
    near = valid(workspace={"points": [[0, 0, 40.5]]},
                 robot=robot(joints=[{"spine": [1, 10], "top": 30, "r_min": 5}]))  # fmt: skip
    assert ProblemSpec.model_validate(near).to_problem().workspace.n_targets == 1
    assert ProblemSpec.model_validate(far).to_problem(check_reach=False).workspace.n_targets == 1


def test_json_schema_documents_the_placement():
    props = ProblemSpec.model_json_schema()["$defs"]["WorkspaceSpec"]["properties"]
    assert props["units"]["anyOf"][0]["enum"] == ["mm", "cm", "m", "in"]
    assert (props["scale"]["minimum"], props["scale"]["maximum"]) == (1e-6, 1e6)
    euler, matrix = props["rotation"]["anyOf"][0]["oneOf"]
    assert [(a["minimum"], a["maximum"]) for a in euler["prefixItems"]] == [(-360, 360)] * 3
    assert len(matrix["prefixItems"]) == 3
    assert (
        "scale about the file's origin"
        in ProblemSpec.model_json_schema()["$defs"]["WorkspaceSpec"]["description"]
        or "intrinsic XYZ" in props["rotation"]["description"]
    )


def test_a_stored_spec_with_every_default_written_out_is_still_valid():
    # the service stores model_dump(mode="json"): an id with the default placement spelled out
    spec = ProblemSpec.model_validate(valid(workspace={"id": WID}))
    again = ProblemSpec.model_validate(spec.model_dump(mode="json"))
    assert again.workspace.id == WID and not again.workspace.placed
    assert ProblemSpec.model_validate(valid(workspace={"id": WID, "units": "cm"}))


def test_the_rotation_turns_the_points_own_approach_directions():
    long = robot(joints=[{"spine": [1, 30], "top": 30, "r_min": 5}])
    ws = {"points": [[10, 0, 0, 1, 0, 0], [0, 0, 20, 0, 0, 1]], "rotation": [0, 0, 90],
          "approach": {"max_angle": 10}}  # fmt: skip
    p = ProblemSpec.model_validate(valid(robot=long, workspace=ws)).to_problem()
    np.testing.assert_array_equal(p.workspace.points, [[0, 10, 0], [0, 0, 20]])
    assert p.constraints is not None and p.constraints.approach is not None
    np.testing.assert_array_equal(p.constraints.approach.directions, [[0, 1, 0], [0, 0, 1]])
    # a direction given for all targets is in the robot's frame already: not turned
    ws = {"points": [[10, 0, 0]], "rotation": [0, 0, 90],
          "approach": {"direction": [1, 0, 0], "max_angle": 10}}  # fmt: skip
    p = ProblemSpec.model_validate(valid(robot=long, workspace=ws)).to_problem()
    np.testing.assert_array_equal(p.constraints.approach.directions, [[1, 0, 0]])


def test_a_misspelt_field_gets_a_did_you_mean():
    import pydantic

    from core.spec import ProblemSpec, format_validation_error

    bad = {"workspace": {"points": [[10, 40, 0]], "pitchh": 2}, "objectiv": "total_length",
           "robot": {"joints": [{"spine": [1, 2], "r_min": 3, "rmin": 4}],
                     "base_tangnet": [0, 1, 0]}, "zzz": 1}  # fmt: skip
    with pytest.raises(pydantic.ValidationError) as info:
        ProblemSpec.model_validate(bad)
    assert format_validation_error(info.value).splitlines() == [
        "workspace.pitchh: Extra inputs are not permitted; did you mean 'pitch'?",
        "robot.joints.0.rmin: Extra inputs are not permitted; did you mean 'r_min'?",
        "robot.base_tangnet: Extra inputs are not permitted; did you mean 'base_tangent'?",
        "objectiv: Extra inputs are not permitted; did you mean 'objective'?",
        "zzz: Extra inputs are not permitted",
    ]


def test_robot_may_name_a_built_in_problem():
    from core.problem.builtins import builtin
    from core.spec import ProblemSpec

    spec = ProblemSpec.model_validate({"workspace": {"points": [[10, 40, 0]]},
                                       "robot": "mobile_platform"})  # fmt: skip
    assert spec.to_problem().robot == builtin("mobile_platform").robot
    with pytest.raises(ValueError, match=r"robot: 'mobile' is not a built-in problem \(mobile_"):
        ProblemSpec.model_validate({"workspace": {"points": [[10, 40, 0]]}, "robot": "mobile"})
