"""Ask/tell optimisers (EDA, GA, with or without select generation) and the make() factory."""

from __future__ import annotations

from typing import Any

from .base import Objective, Optimizer, best_feasible, penalty_fitness, truncation_size
from .eda import EDA
from .ga import GA, polynomial_mutation, polynomial_mutation_values, sbx, sbx_children

ALGORITHMS = ("eda", "ga", "eda-select", "ga-select")
DEFAULT_ALGORITHM = "eda"

__all__ = [
    "ALGORITHMS",
    "DEFAULT_ALGORITHM",
    "EDA",
    "GA",
    "Objective",
    "Optimizer",
    "best_feasible",
    "make",
    "penalty_fitness",
    "polynomial_mutation",
    "polynomial_mutation_values",
    "sbx",
    "sbx_children",
    "truncation_size",
]


def make(name: str, lower: Any, upper: Any, **kwargs: Any) -> Optimizer:
    """The optimiser called name ("eda", "ga", "eda-select", "ga-select") for the bounds.

    The "-select" names turn on select generation; kwargs go to the class (population, seed,
    max_tries, truncation, and the GA's operator settings).
    """
    base, _, suffix = name.partition("-")
    classes: dict[str, type[Optimizer]] = {"eda": EDA, "ga": GA}
    if base not in classes or suffix not in ("", "select"):
        raise ValueError(f"unknown optimiser {name!r}; choose from {', '.join(ALGORITHMS)}")
    if suffix:
        if kwargs.get("select") is False:
            raise ValueError(f"{name!r} means select=True, but select=False was given")
        kwargs["select"] = True
    return classes[base](lower, upper, **kwargs)
