"""The front searches by name (``crdesign optimize --front-algorithm``, ``crdesign study
--objectives``): each makes a pymoo algorithm for a population, importing pymoo only then,
so the command line lists them without loading the engine. core.run.front runs them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class FrontAlgorithm:
    """A front search: its name, what it is, and its pymoo algorithm for a population."""

    name: str
    description: str
    make: Callable[[int], Any]


def _nsga2(population: int) -> Any:
    from pymoo.algorithms.moo.nsga2 import NSGA2

    return NSGA2(pop_size=population)


def _nsga2_lhs(population: int) -> Any:
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.operators.sampling.lhs import LHS

    # a Latin hypercube first generation spreads the designs over the bounds; SBX with a
    # low distribution index (eta 5, pymoo's default 15) and polynomial mutation with eta 10
    # (default 20) take larger steps, which a budget of a few hundred evaluations needs
    return NSGA2(
        pop_size=population,
        sampling=LHS(),
        crossover=SBX(prob=0.9, eta=5),
        mutation=PM(eta=10),
    )


def _smsemoa_lhs(population: int) -> Any:
    from pymoo.algorithms.moo.sms import SMSEMOA
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.operators.sampling.lhs import LHS

    # the same sampling and variation as nsga2-lhs, a whole population of offspring per
    # generation, and survival by least hypervolume contribution instead of crowding
    return SMSEMOA(
        pop_size=population,
        n_offsprings=population,
        sampling=LHS(),
        crossover=SBX(prob=0.9, eta=5),
        mutation=PM(eta=10),
    )


FRONT_ALGORITHMS = {
    a.name: a
    for a in (
        FrontAlgorithm("nsga2", "pymoo's NSGA-II, its library defaults but pop_size", _nsga2),
        FrontAlgorithm(
            "nsga2-lhs",
            "pymoo's NSGA-II with LHS sampling, SBX(prob=0.9, eta=5) and PM(eta=10)",
            _nsga2_lhs,
        ),
        FrontAlgorithm(
            "smsemoa-lhs",
            "pymoo's SMS-EMOA with nsga2-lhs's sampling and variation, n_offsprings = pop_size",
            _smsemoa_lhs,
        ),
    )
}
REFERENCE_FRONT_ALGORITHM = "nsga2"  # what a front study tests the others against
DEFAULT_FRONT_ALGORITHM = "nsga2-lhs"  # chosen by the study in docs/RESULTS.md


def front_algorithm(name: str) -> FrontAlgorithm:
    """The registered front algorithm of that name; ValueError naming the choices."""
    if name not in FRONT_ALGORITHMS:
        raise ValueError(f"unknown front algorithm {name!r}: one of {', '.join(FRONT_ALGORITHMS)}")
    return FRONT_ALGORITHMS[name]


def engine_objective(objectives: list[str]) -> str:
    """The objective the engine evaluates for a front over these objectives: the torque when
    the front asks for it (its reachability is then exact too), else the length."""
    return "total_min_torque" if "total_min_torque" in objectives else "total_length"
