"""The ask/tell optimiser base class, penalty fitness and shared helpers (docs/METHOD.md)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, ClassVar, TypedDict

import numpy as np

from .registry import ALGORITHMS, DEFAULT_POPULATION, MIN_POPULATION

# a vectorised objective, (k, n) designs -> (k,) values, used only by select generation
Objective = Callable[[np.ndarray], np.ndarray]

STATE_VERSION = 1


def penalty_fitness(
    objective: np.ndarray | float,
    reachability_fraction: np.ndarray | float,
    alpha_pct: np.ndarray | float,
    sigma: np.ndarray | float,
) -> np.ndarray:
    """fitness = f + sigma * max(0, alpha - 100 * Theta), vectorised with broadcasting.

    alpha is in percent (95 = 95 %) and Theta is a fraction in [0, 1], converted to percent here,
    so sigma is in objective units per percentage point (docs/METHOD.md, "Fitness and feasibility").
    """
    f = np.asarray(objective, dtype=float)
    theta_pct = 100.0 * np.asarray(reachability_fraction, dtype=float)
    shortfall = np.maximum(0.0, np.asarray(alpha_pct, dtype=float) - theta_pct)
    return np.asarray(f + np.asarray(sigma, dtype=float) * shortfall, dtype=float)


def best_feasible_index(objective: Any, feasible: Any) -> int | None:
    """Index of the feasible design with the lowest objective, or None if there is none.

    Ties go to the lowest index; non-finite objectives never count as the best. The one
    definition of "best feasible" of the optimisers, the runner and studies.
    """
    f = np.asarray(objective, dtype=float).reshape(-1)
    ok = np.asarray(feasible, dtype=bool).reshape(-1)
    if ok.size != f.size:
        raise ValueError(f"objective {f.shape} and feasible {ok.shape} do not match")
    ok = ok & np.isfinite(f)
    if not ok.any():
        return None
    return int(np.flatnonzero(ok)[np.argmin(f[ok])])


def best_feasible(
    X: np.ndarray, objective: np.ndarray, feasible: np.ndarray
) -> tuple[np.ndarray | None, float]:
    """The feasible design with the lowest objective and that objective, or (None, inf)
    (best_feasible_index's choice)."""
    X = np.asarray(X, dtype=float)
    f = np.asarray(objective, dtype=float).reshape(-1)
    ok = np.asarray(feasible, dtype=bool).reshape(-1)
    if X.ndim != 2 or X.shape[0] != f.size or ok.size != f.size:
        raise ValueError(f"X {X.shape}, objective {f.shape}, feasible {ok.shape} do not match")
    i = best_feasible_index(f, ok)
    if i is None:
        return None, math.inf
    return X[i].copy(), float(f[i])


def truncation_size(m: int, truncation: float) -> int:
    """Elite size for m ranked designs: truncation * m rounded half up, in [1, m] (0.5: 50/100)."""
    # rounding (not ceil) so float noise such as 0.3 * 100 = 30.000000000000004 gives 30
    return max(1, min(m, math.floor(truncation * m + 0.5)))


def _enc(values: np.ndarray) -> list[Any]:
    """A float array as nested lists for strict JSON: non-finite values become strings."""

    def one(v: float) -> float | str:
        return v if math.isfinite(v) else str(v)  # "inf", "-inf", "nan"

    a = np.asarray(values, dtype=float)
    if a.ndim == 0:
        return [one(float(a))]
    if a.ndim == 1:
        return [one(float(v)) for v in a]
    return [_enc(row) for row in a]


def _dec(values: Any) -> np.ndarray:
    """Inverse of _enc: nested lists of floats and "inf"/"-inf"/"nan" strings to a float array."""
    return np.array(values, dtype=object).astype(float)


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def _check_prob(name: str, value: float, *, open_low: bool = False) -> float:
    v = float(value)
    if not (math.isfinite(v) and (v > 0 if open_low else v >= 0) and v <= 1):
        interval = "(0, 1]" if open_low else "[0, 1]"
        raise ValueError(f"{name} must be in {interval}, got {value!r}")
    return v


def _check_share(name: str, value: float) -> float:
    """A share of something: a number in (0, 1]."""
    return _check_prob(name, value, open_low=True)


class CommonSettings(TypedDict, total=False):
    """Optimizer.__init__'s settings, which every optimiser takes; a subclass's constructor
    names only its own and passes these on."""

    population: int
    seed: int
    select: bool
    max_tries: int
    truncation: float


def told_arrays(
    n: int, X: Any, fitness: Any, objective: Any, feasible: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """tell()'s arguments checked and converted: X (m >= 1, n) float and the (m,) fitness,
    objective (float) and feasible (bool) of its designs."""
    X = np.array(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != n or X.shape[0] < 1:
        raise ValueError(f"X must be (m >= 1, {n}), got {X.shape}")
    m = X.shape[0]
    fit = np.asarray(fitness, dtype=float).reshape(-1)
    obj = np.asarray(objective, dtype=float).reshape(-1)
    feas = np.asarray(feasible, dtype=bool).reshape(-1)
    for label, a in (("fitness", fit), ("objective", obj), ("feasible", feas)):
        if a.size != m:
            raise ValueError(f"{label} has {a.size} values for {m} designs")
    return X, fit, obj, feas


class Optimizer:
    """Base of the ask/tell optimisers: bounds, generation 0, truncation, f_best, select generation.

    Usage per generation g = 0, 1, ...: ``X = opt.ask(g, objective)``, evaluate X, then
    ``opt.tell(g, X, fitness, objective_values, feasible)``.

    Randomness: every draw of generation g comes from a fresh ``np.random.default_rng([seed, g])``,
    so a run resumed from ``from_state(state())`` after any tell gives bit-identical results.
    Generation 0 is the uniform initial population, drawn here in the base class so that every
    algorithm with the same seed, bounds and population starts from the same designs (the paper
    starts all algorithms of one run index from the same initial population).

    Select generation (``select=True``, for cheap objectives): a generated candidate is accepted
    only if ``objective(candidate) < f_best`` (strictly), f_best being the lowest objective of a
    feasible design told so far; while f_best is inf every candidate is accepted without testing.
    At most ``max_tries`` candidates are tested in one generation; the remaining slots are then
    filled with further candidates without the test. Accepted designs come first in the returned
    population (``last_accepted`` of them), then the filled ones. ``last_tries`` is the number of
    candidates consumed: all tested candidates except those of the final batch that came after
    the one filling the last slot. Candidates are tested in batches (doubling from the population
    size) cut to the remaining try budget, so the objective never sees more than ``max_tries``
    rows in a generation.

    Subclasses set ``algorithm`` and implement ``_fit`` (build the model from the elite) and
    ``_generate`` (k candidates from the model), plus ``_params`` for their extra settings
    (their constructors take those and pass CommonSettings on). One that keeps its model
    otherwise (the library optimisers) replaces ``_propose`` and ``_learn`` instead: ask and
    tell check their arguments and hand generation 1 on, and tell's values, to those.
    """

    algorithm: ClassVar[str] = ""
    name: str

    def __init__(
        self,
        lower: Any,
        upper: Any,
        population: int = DEFAULT_POPULATION,
        seed: int = 0,
        select: bool = False,
        max_tries: int = 10_000,
        truncation: float = 0.5,
    ) -> None:
        lo = np.array(lower, dtype=float).reshape(-1)
        hi = np.array(upper, dtype=float).reshape(-1)
        if lo.size == 0:
            raise ValueError("lower and upper must have at least one variable")
        if lo.shape != hi.shape:
            raise ValueError(f"lower has {lo.size} variables but upper has {hi.size}")
        for label, b in (("lower", lo), ("upper", hi)):
            bad = np.flatnonzero(~np.isfinite(b))
            if bad.size:
                raise ValueError(f"{label}[{bad[0]}] must be finite, got {b[bad[0]]}")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"lower[{i}] = {lo[i]} > upper[{i}] = {hi[i]}")
        self.lower = lo
        self.upper = hi
        self.n = int(lo.size)
        self.population = _check_int("population", population, MIN_POPULATION)
        self.seed = _check_int("seed", seed, 0)
        self.max_tries = _check_int("max_tries", max_tries, 0)
        self.truncation = _check_share("truncation", truncation)
        self.select = bool(select)
        self.name = self.algorithm + ("-select" if self.select else "")
        self.f_best = math.inf
        self.x_best: np.ndarray | None = None
        self.elite: np.ndarray | None = None
        self.elite_fitness: np.ndarray | None = None
        self.generation: int | None = None  # the last generation told
        self.last_tries = 0
        self.last_accepted = 0

    # ---- subclass hooks -------------------------------------------------------------------
    def _fit(self, elite: np.ndarray) -> None:
        raise NotImplementedError

    def _generate(self, rng: np.random.Generator, k: int) -> np.ndarray:
        raise NotImplementedError

    def _params(self) -> dict[str, Any]:
        return {}

    # ---- ask / tell -----------------------------------------------------------------------
    def initial_population(self) -> np.ndarray:
        """Generation 0: uniform within the bounds, from default_rng([seed, 0])."""
        rng = np.random.default_rng([self.seed, 0])
        u = rng.random((self.population, self.n))
        # clip only guards against rounding of lower + (upper - lower) * u
        return np.clip(self.lower + (self.upper - self.lower) * u, self.lower, self.upper)

    def ask(self, generation: int, objective: Objective | None = None) -> np.ndarray:
        """The (population, n) designs of this generation; objective is used only if select."""
        g = _check_int("generation", generation, 0)
        if self.select and objective is None:
            raise ValueError(f"{self.name} uses select generation and needs an objective")
        self.last_tries = 0
        self.last_accepted = 0
        if g == 0:
            return self.initial_population()
        return self._propose(g, objective)

    def _propose(self, g: int, objective: Objective | None) -> np.ndarray:
        """Generation g >= 1 from the model (ask has checked its arguments)."""
        if self.elite is None:
            raise RuntimeError(f"ask({g}) before any tell(): only generation 0 needs no model")
        rng = np.random.default_rng([self.seed, g])
        if not self.select or not math.isfinite(self.f_best):
            return self._checked(self._generate(rng, self.population), self.population)
        assert objective is not None
        return self._select_generation(rng, objective)

    def _checked(self, X: np.ndarray, k: int) -> np.ndarray:
        if X.shape != (k, self.n):
            raise AssertionError(f"_generate returned {X.shape}, expected {(k, self.n)}")
        return X

    def _select_generation(self, rng: np.random.Generator, objective: Objective) -> np.ndarray:
        P = self.population
        parts: list[np.ndarray] = []
        accepted = 0
        tries = 0
        batch = P
        while accepted < P and tries < self.max_tries:
            # never test more than max_tries candidates in total
            k = min(batch, self.max_tries - tries)
            C = self._checked(self._generate(rng, k), k)
            f = np.asarray(objective(C), dtype=float).reshape(-1)
            if f.size != k:
                raise ValueError(f"objective returned {f.size} values for {k} designs")
            idx = np.flatnonzero(f < self.f_best)  # NaN is never accepted
            need = P - accepted
            if idx.size >= need:
                parts.append(C[idx[:need]])
                tries += int(idx[need - 1]) + 1
                accepted = P
                break
            parts.append(C[idx])
            accepted += int(idx.size)
            tries += k
            batch *= 2
        self.last_tries = tries
        self.last_accepted = accepted
        if accepted < P:
            # try limit reached: fill the rest normally, from the same generator
            parts.append(self._checked(self._generate(rng, P - accepted), P - accepted))
        return np.concatenate(parts, axis=0)

    def tell(
        self,
        generation: int,
        X: np.ndarray,
        fitness: np.ndarray,
        objective: np.ndarray,
        feasible: np.ndarray,
    ) -> None:
        """Generation g's designs X (as asked) and their (m,) fitness, objective and feasible
        values, checked and handed to _learn."""
        g = _check_int("generation", generation, 0)
        self._learn(g, *told_arrays(self.n, X, fitness, objective, feasible))

    def _learn(
        self, g: int, X: np.ndarray, fit: np.ndarray, obj: np.ndarray, feas: np.ndarray
    ) -> None:
        """Rank by fitness (stable: ties by index, NaN last), keep the elite, update f_best."""
        m = X.shape[0]
        order = np.argsort(fit, kind="stable")
        keep = order[: truncation_size(m, self.truncation)]
        self.elite = X[keep].copy()
        self.elite_fitness = fit[keep].copy()
        self._update_best(g, X, obj, feas)
        self._fit(self.elite)

    def _update_best(self, g: int, X: np.ndarray, obj: np.ndarray, feas: np.ndarray) -> None:
        """f_best and x_best after generation g's designs; g becomes the last told."""
        x, f = best_feasible(X, obj, feas)
        if x is not None and f < self.f_best:
            self.f_best = f
            self.x_best = x
        self.generation = g

    # ---- state ----------------------------------------------------------------------------
    def state(self) -> dict[str, Any]:
        """Full state as strict-JSON-serialisable data (non-finite floats as strings)."""
        return {
            "version": STATE_VERSION,
            "algorithm": self.algorithm,
            "name": self.name,
            "lower": _enc(self.lower),
            "upper": _enc(self.upper),
            "population": self.population,
            "seed": self.seed,
            "select": self.select,
            "max_tries": self.max_tries,
            "truncation": self.truncation,
            "params": self._params(),
            "generation": self.generation,
            "f_best": _enc(np.array(self.f_best))[0],
            "x_best": None if self.x_best is None else _enc(self.x_best),
            "elite": None if self.elite is None else _enc(self.elite),
            "elite_fitness": None if self.elite_fitness is None else _enc(self.elite_fitness),
            "last_tries": self.last_tries,
            "last_accepted": self.last_accepted,
            "model": self._model_state(),
            "extra": self._extra_state(),
        }

    def _extra_state(self) -> dict[str, Any] | None:
        """What a subclass needs beyond the elite to resume (the library optimisers' tells)."""
        return None

    def _load_extra(self, extra: dict[str, Any] | None) -> None:
        """Restore _extra_state()'s data (called last by from_state)."""

    def _model_state(self) -> dict[str, Any] | None:
        """Informational view of the fitted model (the resume rebuilds it from the elite)."""
        return None

    @classmethod
    def from_state(cls, state: dict[str, Any], live: Optimizer | None = None) -> Optimizer:
        """Rebuild an optimiser from state(); Optimizer.from_state dispatches on the algorithm.

        live : an optimiser of the same run that has been told a prefix of state's
        generations (the one a process kept from the run's previous generation): what it has
        built is taken over instead of being rebuilt (a library optimiser's object, which a
        rebuild replays from the seed), and it must not be used afterwards. Anything else is
        ignored, and the result is the same either way."""
        if state.get("version") != STATE_VERSION:
            raise ValueError(f"unsupported optimiser state version {state.get('version')!r}")
        algorithm = state["algorithm"]
        klass: type[Optimizer]
        if cls is Optimizer:
            # a class's algorithm is the registry name of its plain form (select aside)
            if algorithm not in ALGORITHMS or ALGORITHMS[algorithm].cls.algorithm != algorithm:
                raise ValueError(f"unknown algorithm {algorithm!r}")
            klass = ALGORITHMS[algorithm].cls
        elif algorithm != cls.algorithm:
            raise ValueError(f"state is for {algorithm!r}, not {cls.algorithm!r}")
        else:
            klass = cls
        opt = klass(
            _dec(state["lower"]),
            _dec(state["upper"]),
            population=state["population"],
            seed=state["seed"],
            select=state["select"],
            max_tries=state["max_tries"],
            truncation=state["truncation"],
            **state["params"],
        )
        opt.generation = state["generation"]
        opt.f_best = float(_dec([state["f_best"]])[0])
        opt.x_best = None if state["x_best"] is None else _dec(state["x_best"])
        opt.last_tries = int(state["last_tries"])
        opt.last_accepted = int(state["last_accepted"])
        if state["elite"] is not None:
            opt.elite = _dec(state["elite"]).reshape(-1, opt.n)
            opt.elite_fitness = _dec(state["elite_fitness"])
            opt._fit(opt.elite)
        opt._load_extra(state.get("extra"))
        if live is not None:
            opt._adopt(live)
        return opt

    def _adopt(self, live: Optimizer) -> None:
        """Take over what live has built for this run (from_state's live); here nothing: a
        plain optimiser's state is its whole model."""
