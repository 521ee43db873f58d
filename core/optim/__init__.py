"""Ask/tell optimisers and their one registry: ALGORITHMS (name -> Algorithm), DEFAULT_ALGORITHM
and make(). The runner, the CLI, the HTTP API's schemas and GET /v1/meta all read the names
from here (docs/METHOD.md, "Optimisers")."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .base import (
    DEFAULT_POPULATION,
    MIN_POPULATION,
    Objective,
    Optimizer,
    best_feasible,
    best_feasible_index,
    penalty_fitness,
    truncation_size,
)
from .eda import EDA
from .ga import GA, polynomial_mutation, polynomial_mutation_values, sbx, sbx_children
from .library import (
    CMAES,
    FeasibleCMA,
    LibraryOptimizer,
    PymooDE,
    PymooGA,
    ScreenedCMA,
    feasibility_ranks,
)


@dataclass(frozen=True)
class Algorithm:
    """One optimiser a run can use. ``options`` are fixed keyword arguments of ``cls``;
    ``select`` says it screens candidates with the cheap objective (select generation), so
    it suits only objectives whose select_applies is true; ``peer`` marks an outside
    library's algorithm with its library defaults, kept for comparison."""

    name: str
    cls: type[Optimizer]
    description: str
    options: dict[str, Any] = field(default_factory=dict)
    select: bool = False
    peer: bool = False

    def make(self, lower: Any, upper: Any, **kwargs: Any) -> Optimizer:
        if self.select and kwargs.get("select") is False:
            raise ValueError(f"{self.name!r} means select=True, but select=False was given")
        if self.select:
            kwargs["select"] = True
        return self.cls(lower, upper, **(self.options | kwargs))


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("cma-feasible", FeasibleCMA,
                  "CMA-ES ranking by the feasibility rules, the best fifth of each generation "
                  "as parents, the best design so far kept in every generation"),
        Algorithm("cma-screen", ScreenedCMA,
                  "CMA-ES ranking by the feasibility rules (half the generation as parents) "
                  "that evaluates only samples whose cheap objective can improve the best "
                  "feasible design (the default)", {"parents": 0.5}),
        Algorithm("eda", EDA, "the paper's univariate normal EDA on the penalty fitness"),
        Algorithm("ga", GA, "the paper's GA baseline: truncation, SBX, polynomial mutation"),
        Algorithm("eda-select", EDA, "the paper's EDA with select generation", select=True),
        Algorithm("ga-select", GA, "the paper's GA with select generation", select=True),
        Algorithm("cma-es", CMAES, "the cma package's CMA-ES on the penalty fitness, library "
                  "defaults", peer=True),
        Algorithm("pymoo-ga", PymooGA, "pymoo's GA on the penalty fitness, library defaults",
                  peer=True),
        Algorithm("pymoo-de", PymooDE, "pymoo's DE (DE/best/1/bin) on the penalty fitness, "
                  "library defaults", peer=True),
    )
}  # fmt: skip
# chosen by measurement: the lowest mean best feasible length on mobile_platform and
# deep_sea_mining over 20 seeds of the algorithms compared, and below every outside peer on
# spot_welding (docs/RESULTS.md, "Optimisers compared")
DEFAULT_ALGORITHM = "cma-screen"
assert DEFAULT_ALGORITHM in ALGORITHMS

__all__ = [
    "ALGORITHMS",
    "CMAES",
    "DEFAULT_ALGORITHM",
    "DEFAULT_POPULATION",
    "EDA",
    "GA",
    "MIN_POPULATION",
    "Algorithm",
    "FeasibleCMA",
    "LibraryOptimizer",
    "Objective",
    "Optimizer",
    "PymooDE",
    "PymooGA",
    "ScreenedCMA",
    "best_feasible",
    "best_feasible_index",
    "feasibility_ranks",
    "make",
    "penalty_fitness",
    "polynomial_mutation",
    "polynomial_mutation_values",
    "sbx",
    "sbx_children",
    "truncation_size",
]


def make(name: str, lower: Any, upper: Any, **kwargs: Any) -> Optimizer:
    """The optimiser registered as name (ALGORITHMS) for the bounds; kwargs go to its class
    (population, seed, and the class's own settings)."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown optimiser {name!r}; choose from {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name].make(lower, upper, **kwargs)
