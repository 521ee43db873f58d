"""Problem files: the whole spec of a design problem (robot, workspace, objective, constraints,
run suggestions), as a pydantic model reused by the API."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

from pydantic import (
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationInfo,
    field_validator,
    model_validator,
)

from core.constraints import (
    DEFAULT_CLEARANCE,
    MAX_OBSTACLES,
    Obstacle,
    Obstacles,
    TaskConstraints,
)
from core.ik import DEFAULT_EPSILON
from core.problem import DEFAULT_OBJECTIVE, DEFAULT_SIGMA, Problem, check_reachable
from core.problem import builtins as problems
from core.reachability import DEFAULT_ALPHA, DEFAULT_IK_BAND_LOW

from .limits import (
    MAX_CLEARANCE,
    MAX_EPSILON,
    MAX_JOINTS,
    MAX_SIGMA,
    MIN_CLEARANCE,
    MIN_EPSILON,
    Alpha,
    Clearance,
    Epsilon,
    FileResolver,
    Finite,
    Generations,
    Objective,
    Percent,
    Population,
    Seed,
    Sigma,
    SpecModel,
    WorkspaceResolver,
    wrap_errors,
)
from .obstacle import ObstacleSpec
from .placement import ApproachSpec
from .robot import RobotSpec
from .workspace import WorkspaceSpec


class ProblemSpec(SpecModel):
    """Everything a Problem holds. Fields left out (None) take the built-in problem's value
    when workspace.builtin is given, else the documented default."""

    model_config = ConfigDict(
        extra="forbid",
        frozen=True,
        json_schema_extra={
            "examples": [
                {
                    "name": "two_joint_demo",
                    "workspace": {"points": [[10, 0, 30], [0, 10, 35]]},
                    "robot": {
                        "joints": [
                            {"base": [4, 30], "spine": [2, 30], "r_min": 10},
                            {"spine": [2, 25], "top": [10, 40], "r_min": 8},
                        ]
                    },
                    "objective": "total_length",
                    "alpha": 100,
                }
            ]
        },
    )

    name: str = Field(default="custom", min_length=1, max_length=200, description="Label.")
    workspace: WorkspaceSpec = Field(description="The targets to reach.")
    robot: RobotSpec | None = Field(
        default=None,
        validate_default=True,
        description="The robot; may be left out only with workspace.builtin (then the "
        "built-in problem's robot is used).",
    )
    objective: Objective | None = Field(
        default=None,
        description=f"Objective; default the built-in's, else {DEFAULT_OBJECTIVE!r}.",
    )
    alpha: Alpha | None = Field(
        default=None,
        description=f"Required reachability, percent in (0, 100]; default the built-in's, "
        f"else {DEFAULT_ALPHA:g}.",
    )
    sigma: Sigma = Field(
        default=DEFAULT_SIGMA,
        description=f"Penalty per percentage point of reachability below alpha, in "
        f"[0, {MAX_SIGMA:g}].",
    )
    epsilon: Epsilon = Field(
        default=DEFAULT_EPSILON,
        description=f"IK tolerance to a target, cm, in [{MIN_EPSILON:g}, {MAX_EPSILON:g}].",
    )
    ik_band_low: Percent = Field(
        default=DEFAULT_IK_BAND_LOW,
        description="Run IK when the FK estimate lies in [ik_band_low, alpha), percent.",
    )
    seed: Seed = Field(default=0, description="Common-random-number seed.")
    population: Population | None = Field(
        default=None,
        description="Suggested population size of a run (a run may set its own); default "
        "the built-in's, else the optimiser's default.",
    )
    generations: Generations | None = Field(
        default=None,
        description="Suggested number of generations of a run (a run may set its own); "
        "default the built-in's, else the optimiser's default.",
    )
    obstacles: list[ObstacleSpec] | None = Field(
        default=None,
        max_length=MAX_OBSTACLES,
        description=f"Obstacles the robot's centre line must keep clearance from (at most "
        f"{MAX_OBSTACLES}); default the built-in's, else none; [] for none.",
    )
    clearance: Clearance | None = Field(
        default=None,
        description=f"How far every centre-line point must stay from the obstacles, cm (body "
        f"radius plus margin), in [{MIN_CLEARANCE:g}, {MAX_CLEARANCE:g}]; default the "
        f"built-in's, else {DEFAULT_CLEARANCE:g}.",
    )
    default_design: list[Finite] | None = Field(
        default=None,
        max_length=3 * MAX_JOINTS,
        description="A design (free lengths, cm) to evaluate when none is given; default "
        "the built-in's, else the middle of the bounds.",
    )

    _base_dir: Path | None = PrivateAttr(default=None)

    @model_validator(mode="before")
    @classmethod
    def _builtin_robot(cls, data: Any) -> Any:
        """robot: NAME takes a built-in problem's robot (its joints, bounds and base)."""
        if isinstance(data, dict) and isinstance(data.get("robot"), str):
            name = data["robot"]
            if name not in problems.NAMES:
                raise ValueError(
                    f"robot: {name!r} is not a built-in problem ({', '.join(problems.NAMES)}); "
                    "give a robot's fields or a built-in's name"
                )
            robot = RobotSpec.from_robot(problems.builtin(name).robot)
            data = {**data, "robot": robot.model_dump(mode="json")}
        return data

    @field_validator("robot")
    @classmethod
    def _robot_or_builtin(cls, v: RobotSpec | None, info: ValidationInfo) -> RobotSpec | None:
        ws = info.data.get("workspace")
        if v is None and ws is not None and ws.builtin is None:
            raise ValueError(
                "a robot is required unless workspace.builtin names a built-in problem"
            )
        return v

    @field_validator("default_design")
    @classmethod
    def _design_fits(cls, v: list[float] | None, info: ValidationInfo) -> list[float] | None:
        robot = info.data.get("robot")
        if v is not None and robot is not None:
            robot.to_robot().check_design(v)
        return v

    @classmethod
    def builtin(cls, name: str, seed: int = 0) -> ProblemSpec:
        """The spec equivalent to core.problem.builtins.builtin(name, seed)."""
        p = problems.builtin(name, seed=seed)
        tc = p.constraints
        ap, obs = (None, None) if tc is None else (tc.approach, tc.obstacles)
        return cls(
            name=p.name,
            workspace=WorkspaceSpec(
                builtin=name,
                pitch=p.workspace.pitch,
                approach=None if ap is None else ApproachSpec(max_angle=ap.max_angle),
            ),
            obstacles=None if obs is None else [ObstacleSpec(builtin=o.label) for o in obs.items],
            clearance=None if obs is None else obs.clearance,
            robot=RobotSpec.from_robot(p.robot),
            objective=cast(Objective, p.objective),
            alpha=p.alpha,
            sigma=p.sigma,
            epsilon=p.epsilon,
            ik_band_low=p.ik_band_low,
            seed=p.seed,
            generations=problems.GENERATIONS[name],
            default_design=None if p.default_design is None else list(p.default_design),
        )

    @property
    def base_dir(self) -> Path | None:
        """The directory of the problem file this spec was read from (None: not a file)."""
        return self._base_dir

    @property
    def objective_name(self) -> str:
        """The objective this spec gives, else its built-in's, else the default."""
        if self.objective is not None:
            return self.objective
        if self.workspace.builtin is not None:
            return problems.builtin(self.workspace.builtin).objective
        return DEFAULT_OBJECTIVE

    @property
    def suggested_generations(self) -> int | None:
        """The generations this spec suggests for a run, else its built-in's (None: none)."""
        if self.generations is not None:
            return int(self.generations)
        if self.workspace.builtin is not None:
            return problems.GENERATIONS[self.workspace.builtin]
        return None

    def to_problem(
        self,
        resolver: WorkspaceResolver | None = None,
        base_dir: str | Path | None = None,
        *,
        allow_paths: bool = True,
        max_targets: int | None = None,
        check_reach: bool = True,
        files: FileResolver | None = None,
    ) -> Problem:
        """Build the Problem. resolver(id, pitch, placement) turns a stored workspace id into a
        Workspace, files(id) an uploaded file into its bytes and name (for obstacles); base_dir
        anchors a relative file path (default: the spec file's directory when the
        spec came from load_spec). See WorkspaceSpec.build for the other options.
        check_reach=False builds a problem whose targets are all beyond the robot's reach
        (for a preview). Raises ValueError with a user-facing message."""
        ref = None
        if self.workspace.builtin is not None:
            ref = problems.builtin(self.workspace.builtin, seed=self.seed)
        robot = self.robot.to_robot() if self.robot is not None else None
        if robot is None:
            assert ref is not None  # enforced by validation
            robot = ref.robot
        workspace, directions = self.workspace.build(
            resolver,
            self._base_dir if base_dir is None else base_dir,
            allow_paths=allow_paths,
            max_targets=max_targets,
            files=files,
        )
        design: tuple[float, ...] | None = None
        if self.default_design is not None:
            design = tuple(self.default_design)  # Problem checks it against the robot
        elif ref is not None and self.robot is None:
            design = ref.default_design
        constraints = TaskConstraints(
            wrap_errors(
                "workspace.approach", lambda: self.workspace.to_approach(workspace, directions)
            ),
            self._obstacles(
                ref, self._base_dir if base_dir is None else base_dir, allow_paths, files
            ),
        )
        problem = Problem(
            name=self.name,
            robot=robot,
            workspace=workspace,
            objective=self.objective_name,
            alpha=_pick(self.alpha, ref.alpha if ref else None, DEFAULT_ALPHA),
            sigma=float(self.sigma),
            seed=int(self.seed),
            epsilon=float(self.epsilon),
            ik_band_low=float(self.ik_band_low),
            default_design=design,
            constraints=constraints,
        )
        if check_reach:
            check_reachable(problem)  # a run that can reach nothing is refused with the reason
        return problem

    def _obstacles(
        self,
        ref: Problem | None,
        base_dir: str | Path | None,
        allow_paths: bool,
        files: FileResolver | None = None,
    ) -> Obstacles | None:
        """The problem's obstacles: these specs, else the built-in's (with this clearance)."""
        held = ref.constraints.obstacles if ref is not None and ref.constraints else None
        if self.obstacles is None and held is None:
            if self.clearance is not None:
                raise ValueError("clearance: it needs obstacles (give obstacles)")
            return None
        clearance = float(
            _pick(self.clearance, held.clearance if held else None, DEFAULT_CLEARANCE)
        )
        if self.obstacles is None:
            assert held is not None
            return held if clearance == held.clearance else Obstacles.build(held.items, clearance)
        if not self.obstacles:
            return None
        items: list[Obstacle] = []
        for i, o in enumerate(self.obstacles):
            try:
                items.append(o.to_obstacle(base_dir, allow_paths=allow_paths, files=files))
            except ValueError as exc:
                raise ValueError(f"obstacles.{i}: {exc}") from exc
        return wrap_errors("obstacles", lambda: Obstacles.build(items, clearance))


def _pick(*values: Any) -> Any:
    """The first value that is not None."""
    return next(v for v in values if v is not None)
