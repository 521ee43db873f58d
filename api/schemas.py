"""Request and response bodies of the HTTP API (Create models in, Public models out)."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationInfo,
    ValidatorFunctionWrapHandler,
    model_validator,
)

from core.optim import ALGORITHMS, DEFAULT_ALGORITHM
from core.reachability import DEFAULT_MODE
from core.run import GenerationRecord
from core.run.front import FRONT_OBJECTIVES
from core.spec import (
    Alpha,
    Epsilon,
    Generations,
    Pitch,
    PlacementSpec,
    Population,
    ProblemSpec,
    RobotSpec,
    Seed,
    SurfaceSpec,
)
from core.spec.counts import expand, joint_range
from core.workspace.filetypes import FORMATS, words
from worker.states import JobState

if TYPE_CHECKING:
    Algorithm = str
else:
    # the registry's names, in its order (core/optim)
    Algorithm = Literal[tuple(ALGORITHMS)]
if TYPE_CHECKING:
    FrontObjective = str
else:
    FrontObjective = Literal[tuple(FRONT_OBJECTIVES)]
JobKind = Literal["run", "front", "counts"]
# the reference mode is for benchmarks, not jobs
ServiceMode = Literal["fast", "paper"]


class JobCreate(BaseModel):
    """A design problem and how to search it. Stored as given, with the run settings left
    out filled in (the problem's suggestions, else the defaults, as in-process)."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "problem": {"workspace": {"builtin": "mobile_platform"}},
                    "algorithm": DEFAULT_ALGORITHM,
                    "population": 20,
                    "generations": 5,
                    "seed": 1,
                }
            ]
        },
    )

    problem: ProblemSpec
    algorithm: Algorithm | None = Field(
        default=None,
        description=f"Optimiser (default {DEFAULT_ALGORITHM}); the -select variants need an "
        "objective whose select_applies is true (GET /v1/meta).",
    )
    population: Population | None = Field(
        default=None, description="Designs per generation; default the problem's."
    )
    generations: Generations | None = Field(
        default=None, description="Number of generations; default the problem's."
    )
    seed: Seed = Field(default=0, description="Optimiser seed.")
    mode: ServiceMode | None = Field(
        default=None, description=f"Reachability evaluation mode (default {DEFAULT_MODE})."
    )
    allow_infeasible: bool = Field(
        default=False,
        description="Run even when the workspace shows that no design can reach alpha (more "
        "targets beyond the longest reach of any design than alpha leaves out); otherwise 422.",
    )
    objectives: list[FrontObjective] | None = Field(
        default=None,
        min_length=2,
        max_length=3,
        description="A front instead of one best: two or three different objectives "
        "(reach is maximised, the others minimised), searched with NSGA-II; the result's "
        "`front` holds the non-dominated feasible designs.",
    )
    alpha: Alpha | None = Field(
        default=None,
        description="With objectives: the lowest reachability on the front, percent "
        "(default the problem's alpha).",
    )
    # a problem whose robot.joints is a joint-count range: its problem per count
    _counts: dict[int, ProblemSpec] | None = PrivateAttr(default=None)
    _range: dict[str, Any] | None = PrivateAttr(default=None)

    @model_validator(mode="wrap")
    @classmethod
    def _joint_range(
        cls, data: Any, handler: ValidatorFunctionWrapHandler, info: ValidationInfo
    ) -> JobCreate:
        """A problem whose robot.joints is {count: [fewest, most], joint, last} is expanded
        into one problem per count (each validated as any problem is); the job validates
        as the fewest count's, and keeps every count's problem."""
        problem = data.get("problem") if isinstance(data, dict) else None
        if not isinstance(problem, dict) or joint_range(problem) is None:
            return handler(data)
        counts = expand(problem)
        job = handler({**data, "problem": counts[min(counts)]})
        job._counts = counts
        job._range = problem
        return job

    @model_validator(mode="after")
    def _front_settings(self) -> JobCreate:
        if self.objectives is not None:
            if len(set(self.objectives)) != len(self.objectives):
                raise ValueError("objectives: give two or three different names")
            if self.algorithm is not None:
                raise ValueError("algorithm: a front is searched with NSGA-II; leave it out")
            if self._counts is not None:
                raise ValueError(
                    "objectives: a joint-count range searches one best per count; give a "
                    "joints list for a front"
                )
        elif self.alpha is not None:
            raise ValueError("alpha: only with objectives (a single best uses the problem's)")
        return self

    @property
    def counts(self) -> dict[int, ProblemSpec] | None:
        """The problem of each joint count, or None for a problem with a joints list."""
        return self._counts

    @property
    def range_problem(self) -> dict[str, Any] | None:
        """The problem with its joint-count range as given, or None."""
        return self._range


class BestPublic(BaseModel):
    """The best feasible design so far (lengths in cm, reachability a fraction)."""

    x: list[float]
    objective: float
    reachability: float
    lengths: dict[str, float]


class VariablePublic(BaseModel):
    """One design variable: a free length and its bounds, cm."""

    name: str
    lower: float
    upper: float


class CountPublic(BaseModel):
    """One joint count of a range job: its own job and how far it is."""

    joints: int
    id: str = Field(description="The count's job (GET /v1/jobs/{id}).")
    state: JobState | None = Field(description="null: the count's job has expired.")
    generation: int
    generations: int
    evaluations_done: int
    evaluations_total: int
    best: BestPublic | None = None


class JobPublic(BaseModel):
    """A job as clients show it: its state and progress, and what it optimises."""

    id: str
    kind: JobKind = Field(
        default="run",
        description="run: one best design; front: a front over objectives; counts: a "
        "joint-count range, one child job per count (counts).",
    )
    state: JobState
    created_at: datetime
    updated_at: datetime
    generation: int = Field(description="Generations recorded so far.")
    generations: int
    population: int
    algorithm: str
    seed: int
    mode: str
    objective: str
    unit: str = Field(description="Unit of the objective and of best.objective.")
    variables: list[VariablePublic] = Field(
        description="The design variables in design-vector order (best.x follows it)."
    )
    n_targets: int
    warnings: list[str] = Field(
        default_factory=list,
        description="Hints in words: a workspace over 10 m or under 1 cm across (wrong "
        "units?), targets beyond the longest reach of any design.",
    )
    evaluations_done: int
    evaluations_total: int
    best: BestPublic | None = None
    history: list[GenerationRecord] = Field(
        default_factory=list, description="One record per generation; empty in lists."
    )
    error: str | None = None
    objectives: list[str] | None = Field(default=None, description="A front job's objectives.")
    alpha: float | None = Field(
        default=None, description="A front job's lowest reachability on the front, percent."
    )
    front_size: int | None = Field(
        default=None, description="A front job: the designs on its front so far."
    )
    counts: list[CountPublic] | None = Field(
        default=None, description="A joint-count range job: one entry per count, in order."
    )
    parent: str | None = Field(
        default=None, description="A count's job: the range job it belongs to."
    )
    joints: int | None = Field(default=None, description="A count's job: its joint count.")
    resumed_from: str | None = Field(
        default=None, description="A resumed run: the job whose saved run it continues."
    )


class ObjectivePublic(BaseModel):
    name: str
    unit: str
    description: str
    select_applies: bool = Field(description="Whether the -select algorithms can be used.")


class WorkspaceMetaPublic(BaseModel):
    """What a workspace file may be and how it is read, for a client's file form."""

    formats: dict[str, str] = Field(description="Format keys and the names messages use.")
    suffixes: list[str] = Field(description="File name suffixes read by their format.")
    units: list[str] = Field(description="Length units a file may be read in.")
    default_units: str = Field(description="The units of a file that states none.")
    step_units: str = Field(description="The units a STEP file's numbers arrive in.")
    default_pitch: float = Field(description="cm.")
    min_pitch: float = Field(description="cm.")
    max_pitch: float = Field(description="cm.")


class MetaPublic(BaseModel):
    """The names the service's layers share, for clients that render them."""

    job_states: list[str]
    final_states: list[str] = Field(description="A job in one of these never changes again.")
    objectives: list[ObjectivePublic]
    default_objective: str
    algorithms: list[str]
    default_algorithm: str
    modes: list[str]
    default_mode: str
    workspace: WorkspaceMetaPublic


class ComparePublic(BaseModel):
    """Runs side by side, as ``crdesign compare`` tables them: one column per job."""

    runs: list[str] = Field(description="The job ids, in the order asked for.")
    differ: list[str] = Field(description="The settings whose values differ between the jobs.")
    rows: list[list[Any]] = Field(
        description="Rows of [label, value of each job]: the settings that differ, objective, "
        "reachability %, feasible, wall time s, generations, then each design length (cm)."
    )
    curves: dict[str, list[tuple[int, float | None]]] = Field(
        description="Per job: [generation, best feasible objective so far] of each generation."
    )


class JobsPublic(BaseModel):
    data: list[JobPublic] = Field(description="Newest first.")
    count: int


class PlacementPublic(BaseModel):
    """Where the file sits in the robot frame: x = R (f x_file) + t (docs/METHOD.md)."""

    units: str | None = Field(description="Unit of the file's numbers; null: cm (or STEP's own).")
    scale: float
    rotation: list[list[float]] = Field(description="3x3 rotation matrix, rows.")
    translation: list[float] = Field(description="cm, robot frame.")


class UploadQuotaPublic(BaseModel):
    """The caller's stored uploads against their quota (0: no limit)."""

    uploads: int
    max_uploads: int
    bytes: int = Field(description="Stored: each upload's file and its targets.")
    max_bytes: int


class WorkspacePublic(BaseModel):
    """An uploaded workspace in the robot frame, cm: its file placed and voxelised."""

    id: str
    kind: str = Field(description='"mesh" or "points".')
    source: str
    n_targets: int
    pitch: float = Field(description="Voxel edge, cm.")
    bounds: list[list[float]] = Field(description="Min and max corner of the targets, cm.")
    bodies: int
    volume: float = Field(description="Mesh volume, cm^3.")
    format: str | None = Field(default=None, description=f"{words(FORMATS)}.")
    units: str | None = Field(default=None, description="The unit the file was read in.")
    stated_units: str | None = Field(
        default=None,
        description="The length unit a STEP file states (mm, cm, m or in), which its reader "
        "converts from to the metres of units; null for other formats.",
    )
    placement: PlacementPublic | None = None
    extent: list[float] | None = Field(
        default=None, description="Span of the placed file per axis, cm."
    )
    centroid: list[float] | None = Field(default=None, description="Mean of the targets, cm.")
    warnings: list[str] = Field(
        default_factory=list,
        description="Hints in words: over 10 m or under 1 cm across (with the units that "
        "would fit), and, in a preview with a robot, targets beyond its reach.",
    )
    quota: UploadQuotaPublic | None = Field(
        default=None, description="The caller's stored uploads against their quota, now."
    )


MAX_PREVIEW_POINTS = 20_000
MAX_PREVIEW_FACES = 20_000


class WorkspacePreview(PlacementSpec):
    """How to place an uploaded workspace's file for a look before a job: the same
    placement block (and pitch) as a job's workspace; a field left out takes the upload's."""

    pitch: Pitch | None = Field(default=None, description="Voxel edge, cm; default the upload's.")
    surface: SurfaceSpec | None = Field(
        default=None,
        description="Targets on the part's surface, as a job's workspace.surface (not kept "
        "with the upload: give it again in the job).",
    )
    robot: RobotSpec | None = Field(
        default=None,
        description="The robot the job will use: adds its base pose and reach, and the hints "
        "about targets beyond it.",
    )
    epsilon: Epsilon = Field(default=1.0, description="IK tolerance to a target, cm.")
    alpha: Alpha | None = Field(default=None, description="Required reachability, percent.")
    points: int = Field(
        default=2000,
        strict=True,
        ge=0,
        le=MAX_PREVIEW_POINTS,
        description="How many targets to return for a view (evenly spread over them).",
    )
    mesh: bool = Field(
        default=False,
        description=f"Return the placed mesh's triangles (a mesh file; its convex hull's "
        f"beyond {MAX_PREVIEW_FACES:,} triangles): an uploaded obstacle's outline for a view.",
    )


class BasePublic(BaseModel):
    position: list[float] = Field(description="cm, robot frame.")
    tangent: list[float] = Field(description="The base's direction (normalised).")
    longest_reach: float = Field(description="cm: every length at its upper bound.")
    nearest_target: float = Field(description="cm from the base.")
    beyond_reach: int = Field(description="Targets no design can reach.")


class PreviewMesh(BaseModel):
    vertices: list[list[float]] = Field(description="cm, robot frame.")
    faces: list[list[int]] = Field(description="Triangles: three indices into vertices.")


class WorkspacePreviewPublic(WorkspacePublic):
    base: BasePublic | None = Field(default=None, description="Given a robot: its base and reach.")
    points: list[list[float]] = Field(description="Up to the requested number of targets, cm.")
    normals: list[list[float]] | None = Field(
        default=None,
        description="Surface targets: the outward unit normal of each target in points.",
    )
    directions: list[list[float]] | None = Field(
        default=None,
        description="A point file with columns nx, ny, nz: the approach direction (unit, "
        "robot frame) of each target in points.",
    )
    mesh: PreviewMesh | None = Field(
        default=None,
        description="Asked for with mesh: the placed mesh, robot frame, cm (none for a point "
        "file, or over the limit even as a hull).",
    )


class Readiness(BaseModel):
    redis: bool
    workers: int = Field(description="Workers alive (a heartbeat within its time to live).")
    worker_names: list[str] | None = Field(
        default=None, description="Their names; only with the metrics token."
    )


class ErrorPublic(BaseModel):
    """A refused request: a message, or (for a request that does not fit the schema) one
    entry per refused field."""

    detail: str | list[dict[str, Any]] = Field(
        description="The reason; for a malformed request a list of {loc, msg, type, input} "
        "(input an excerpt of at most 100 characters)."
    )


class ResumeCreate(BaseModel):
    """How far a resumed run goes: its total generations, counting those already done."""

    model_config = ConfigDict(extra="forbid")

    generations: int | None = Field(
        default=None,
        ge=1,
        description="The run's total generations (default: a cancelled run's own; a "
        "succeeded run, to run longer, needs more than it has done).",
    )
