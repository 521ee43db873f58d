"""The built-in problems by name: the paper's three recreated application problems and two with
task constraints (docs/METHOD.md)."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import trimesh

from core.constraints import Approach, Obstacle, Obstacles, TaskConstraints
from core.problem.problem import Problem
from core.problem.robot import Robot
from core.workspace import DEFAULT_PITCH, Workspace

DATA = Path(__file__).parent / "data"
NAMES = (
    "mobile_platform",
    "deep_sea_mining",
    "spot_welding",
    "spot_welding_oriented",
    "through_hatch",
)
POINT_PROBLEMS = {
    "spot_welding": "spot_welding_points.json",
    "spot_welding_oriented": "spot_welding_points.json",
}
ORIENTED = ("spot_welding_oriented",)  # built-ins whose targets carry approach directions
OBSTACLES = {"bulkhead": "through_hatch_bulkhead.stl"}  # obstacle meshes shipped in DATA
HATCH_CLEARANCE = 1.5  # cm: a 1 cm thick arm and half a centimetre of margin

# The paper's 3-joint robot: design vector (l_b1, l_s1, l_b2, l_s2, l_b3, l_s3, l_t3),
# top lengths of joints 1 and 2 fixed at zero (they duplicate the next joint's base).
FREE = ((0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1), (2, 2))
LOWER = (4.0, 2.675, 4.0, 2.173, 4.0, 2.173, 36.0)
UPPER = (30.0, 32.1, 30.0, 26.076, 30.0, 26.076, 60.0)
R_MIN = (10.22, 8.3, 8.3)
ZERO = ((0.0, 0.0, 0.0),) * 3


def _robot(position, tangent, normal) -> Robot:
    return Robot(
        lengths=ZERO,
        free=FREE,
        lower=LOWER,
        upper=UPPER,
        r_min=R_MIN,
        base_position=position,
        base_tangent=tangent,
        base_normal=normal,
        payload=1.0,
        joint_masses=(1.0, 1.0, 1.0),
        gravity=(0.0, 0.0, -9.81),
    )


@cache
def workspace(name: str) -> Workspace:
    """The built-in problem's workspace, voxelised once per process."""
    if name in POINT_PROBLEMS:
        points = json.loads((DATA / POINT_PROBLEMS[name]).read_text())
        return Workspace.from_points(points, label=name)
    return Workspace.from_stl(DATA / f"{name}.stl", pitch=DEFAULT_PITCH, label=name)


@cache
def constraints(name: str) -> TaskConstraints | None:
    """The built-in problem's task constraints (None for the paper's three), built once."""
    from core.problem.builtins.geometry import SPOT_WELDING_MAX_ANGLE, spot_welding_normal

    if name == "spot_welding_oriented":
        n = workspace(name).n_targets
        return TaskConstraints(Approach.uniform(spot_welding_normal(), SPOT_WELDING_MAX_ANGLE, n))
    if name == "through_hatch":
        wall = Obstacle(obstacle_mesh("bulkhead"), "bulkhead")
        return TaskConstraints(obstacles=Obstacles.build([wall], HATCH_CLEARANCE))
    return None


def obstacle_mesh(name: str) -> trimesh.Trimesh:
    """A shipped obstacle mesh by name (one of OBSTACLES), cm."""
    from core.workspace import parse_stl

    if name not in OBSTACLES:
        raise ValueError(
            f"unknown built-in obstacle {name!r}; choose one of {', '.join(OBSTACLES)}"
        )
    vertices, faces = parse_stl((DATA / OBSTACLES[name]).read_bytes())
    return trimesh.Trimesh(vertices=vertices, faces=faces, process=True)


# base pose (position, tangent, normal), objective, alpha %, generations, a default design;
# the generations are the paper's run length for the problem (a run setting, not the problem's)
_SETTINGS = {
    "mobile_platform": (
        ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        "total_length",
        95.0,
        20,
        [10.0, 25.0, 10.0, 20.0, 10.0, 20.0, 45.0],
    ),
    "deep_sea_mining": (
        ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),
        "total_length",
        95.0,
        20,
        [10.0, 25.0, 10.0, 20.0, 10.0, 20.0, 45.0],
    ),
    "spot_welding": (
        ((75.0, 45.0, -70.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        "total_min_torque",
        100.0,
        30,
        [20.0, 30.0, 15.0, 25.0, 10.0, 25.0, 50.0],
    ),
    "spot_welding_oriented": (
        ((75.0, 45.0, -70.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        "total_min_torque",
        100.0,
        30,
        [20.0, 30.0, 15.0, 25.0, 10.0, 25.0, 50.0],
    ),
    "through_hatch": (
        ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        "total_length",
        95.0,
        20,
        [16.0, 15.0, 10.0, 12.0, 8.0, 25.0, 38.0],
    ),
}
GENERATIONS = {name: s[3] for name, s in _SETTINGS.items()}


def builtin(name: str, seed: int = 0) -> Problem:
    """A fresh Problem for one of NAMES; ``seed`` is its common-random-number seed."""
    if name not in NAMES:
        raise ValueError(f"unknown built-in problem {name!r}; choose one of {', '.join(NAMES)}")
    pose, objective, alpha, _, default = _SETTINGS[name]
    return Problem(
        name,
        _robot(*pose),
        workspace(name),
        objective,
        alpha=alpha,
        seed=seed,
        default_design=tuple(default),
        constraints=constraints(name),
    )
