"""The optimisers' one registry: ALGORITHMS (name -> Algorithm), DEFAULT_ALGORITHM, the run
size defaults and make(). The runner, the CLI, the HTTP API's schemas and GET /v1/meta all read
the names from here (docs/METHOD.md, "Optimisers").

Light by rule: it imports no numerical library, so the command line builds its parser
without loading the engine. Each Algorithm names its class by import path; make() imports it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from importlib import import_module
from typing import Any

MIN_POPULATION = 2  # the feasibility ranks and the EDA's variance need two designs
DEFAULT_POPULATION = 100
DEFAULT_GENERATIONS = 20


@dataclass(frozen=True)
class Algorithm:
    """One optimiser a run can use. ``factory`` is its class as ``module:Class`` under
    core.optim; ``options`` are fixed keyword arguments of that class; ``select`` says it
    screens candidates with the cheap objective (select generation), so it suits only
    objectives whose select_applies is true; ``peer`` marks an outside library's algorithm
    with its library defaults, kept for comparison."""

    name: str
    factory: str
    description: str
    options: dict[str, Any] = field(default_factory=dict)
    select: bool = False
    peer: bool = False

    @cached_property
    def cls(self) -> type[Any]:
        """The class (a core.optim.base.Optimizer), imported on first use: the registry
        does not import the optimisers, which import the numerical libraries."""
        module, _, name = self.factory.partition(":")
        cls: type[Any] = getattr(import_module(f"core.optim.{module}"), name)
        return cls

    def make(self, lower: Any, upper: Any, **kwargs: Any) -> Any:
        if self.select and kwargs.get("select") is False:
            raise ValueError(f"{self.name!r} means select=True, but select=False was given")
        if self.select:
            kwargs["select"] = True
        return self.cls(lower, upper, **(self.options | kwargs))


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm(
            "cma-feasible",
            "library:FeasibleCMA",
            "CMA-ES ranking by the feasibility rules, the best fifth of each generation "
            "as parents, the best design so far kept in every generation",
        ),
        Algorithm(
            "cma-screen",
            "library:ScreenedCMA",
            "CMA-ES ranking by the feasibility rules (half the generation as parents) "
            "that evaluates only samples whose cheap objective can improve the best "
            "feasible design (the default)",
            {"parents": 0.5},
        ),
        Algorithm("eda", "eda:EDA", "the paper's univariate normal EDA on the penalty fitness"),
        Algorithm("ga", "ga:GA", "the paper's GA baseline: truncation, SBX, polynomial mutation"),
        Algorithm("eda-select", "eda:EDA", "the paper's EDA with select generation", select=True),
        Algorithm("ga-select", "ga:GA", "the paper's GA with select generation", select=True),
        Algorithm(
            "cma-es",
            "library:CMAES",
            "the cma package's CMA-ES on the penalty fitness, library defaults",
            peer=True,
        ),
        Algorithm(
            "pymoo-ga",
            "library:PymooGA",
            "pymoo's GA on the penalty fitness, library defaults",
            peer=True,
        ),
        Algorithm(
            "pymoo-de",
            "library:PymooDE",
            "pymoo's DE (DE/best/1/bin) on the penalty fitness, library defaults",
            peer=True,
        ),
    )
}
# chosen by measurement: the lowest mean best feasible length on mobile_platform and
# deep_sea_mining over 20 seeds of the algorithms compared, and below every outside peer on
# spot_welding (docs/RESULTS.md, "Optimisers compared")
DEFAULT_ALGORITHM = "cma-screen"
assert DEFAULT_ALGORITHM in ALGORITHMS
# what `crdesign study` compares by default: the default, the paper's two and the peers
STUDY_ALGORITHMS = tuple(
    dict.fromkeys([DEFAULT_ALGORITHM, "eda", "ga", *(a for a in ALGORITHMS if ALGORITHMS[a].peer)])
)


def make(name: str, lower: Any, upper: Any, **kwargs: Any) -> Any:
    """The optimiser registered as name (ALGORITHMS) for the bounds; kwargs go to its class
    (population, seed, and the class's own settings): a core.optim.base.Optimizer."""
    if name not in ALGORITHMS:
        raise ValueError(f"unknown optimiser {name!r}; choose from {', '.join(ALGORITHMS)}")
    return ALGORITHMS[name].make(lower, upper, **kwargs)
