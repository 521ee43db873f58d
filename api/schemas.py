"""Request and response bodies of the HTTP API (Create models in, Public models out)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from core.runner import DEFAULT_ALGORITHM, DEFAULT_MODE, GenerationRecord
from core.spec import Generations, Population, ProblemSpec, Seed
from worker.states import JobState

Algorithm = Literal["eda", "ga", "eda-select", "ga-select"]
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
                    "algorithm": "eda",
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


class JobPublic(BaseModel):
    """A job as clients show it: its state and progress, and what it optimises."""

    id: str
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
    evaluations_done: int
    evaluations_total: int
    best: BestPublic | None = None
    history: list[GenerationRecord] = Field(
        default_factory=list, description="One record per generation; empty in lists."
    )
    error: str | None = None


class ObjectivePublic(BaseModel):
    name: str
    unit: str
    description: str
    select_applies: bool = Field(description="Whether the -select algorithms can be used.")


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


class JobsPublic(BaseModel):
    data: list[JobPublic] = Field(description="Newest first.")
    count: int


class WorkspacePublic(BaseModel):
    id: str
    kind: str = Field(description='"mesh" or "points".')
    source: str
    n_targets: int
    pitch: float = Field(description="Voxel edge, cm.")
    bounds: list[list[float]] = Field(description="Min and max corner of the targets, cm.")
    bodies: int
    volume: float = Field(description="Mesh volume, cm^3.")


class Readiness(BaseModel):
    redis: bool
    workers: list[str]
