"""Request and response bodies of the HTTP API (Create models in, Public models out)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from core.runner import GenerationRecord
from core.spec import Generations, Population, ProblemSpec, Seed
from worker.states import JobState

Algorithm = Literal["eda", "ga", "eda-select", "ga-select"]


class JobCreate(BaseModel):
    """A design problem and how to search it. Stored as given, with population and
    generations filled in from the problem's defaults when left out."""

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
    algorithm: Algorithm = Field(
        default="eda", description="Optimiser; the -select variants need total_length."
    )
    population: Population | None = Field(
        default=None, description="Designs per generation; default the problem's."
    )
    generations: Generations | None = Field(
        default=None, description="Number of generations; default the problem's."
    )
    seed: Seed = Field(default=0, description="Optimiser seed.")
    mode: Literal["fast", "paper"] = Field(
        default="fast", description="Reachability evaluation mode."
    )


class BestPublic(BaseModel):
    """The best feasible design so far (lengths in cm, reachability a fraction)."""

    x: list[float]
    objective: float
    reachability: float
    lengths: dict[str, float]


class JobPublic(BaseModel):
    id: str
    state: JobState
    created_at: datetime
    updated_at: datetime
    generation: int = Field(description="Generations recorded so far.")
    generations: int
    population: int
    evaluations_done: int
    evaluations_total: int
    best: BestPublic | None = None
    history: list[GenerationRecord] = Field(
        default_factory=list, description="One record per generation; empty in lists."
    )
    error: str | None = None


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
