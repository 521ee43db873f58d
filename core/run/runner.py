"""The generation loop every front end uses: ask, evaluate through an Evaluator, tell, record.

A :class:`Run` holds everything about one optimisation (settings, optimiser state, history,
every evaluation) and moves one generation at a time: ``ask()`` gives the next generation's
designs, ``record()`` takes their evaluations. It never evaluates anything itself, so the
in-process loop (:func:`run_local`) and the service (which records a generation when its
last evaluation arrives) drive the same code. Its state is plain JSON, so a run can be saved
after any generation and resumed bit-identically: every random draw comes from generators
seeded by (seed, generation).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from core.optim import (
    ALGORITHMS,
    DEFAULT_ALGORITHM,
    DEFAULT_GENERATIONS,
    DEFAULT_POPULATION,
    MIN_POPULATION,
    best_feasible_index,
)
from core.optim import make as make_optimizer
from core.optim.base import Optimizer
from core.problem import OBJECTIVES, Problem, objective_kind
from core.reachability import DEFAULT_MODE, MODES

if TYPE_CHECKING:
    from core.spec import ProblemSpec


@dataclass
class EvalRecord:
    """One design's evaluation inside a run (lengths in cm; reachability a fraction).

    estimated : the reachability was extrapolated (a design certified to lie far below
    alpha, docs/METHOD.md "Estimated reachability far below alpha"); otherwise it is exact.
    """

    generation: int
    index: int
    x: list[float]
    objective: float
    reachability: float
    fitness: float
    feasible: bool
    seconds: float
    estimated: bool = False


@dataclass
class GenerationRecord:
    """What one generation left: the best feasible design so far and the fitness spread."""

    generation: int
    best_x: list[float] | None
    best_objective: float | None
    best_reachability: float | None
    fitness_min: float
    fitness_q25: float
    fitness_median: float
    fitness_q75: float
    fitness_max: float
    n_feasible: int
    eval_seconds: float


def evaluate_design(problem: Problem, generation: int, index: int, x, mode: str) -> EvalRecord:
    """Evaluate one design of a run; the unit of work of every evaluator."""
    ev = problem.evaluate(np.asarray(x, dtype=float), mode=mode)
    return EvalRecord(
        generation=generation,
        index=index,
        x=[float(v) for v in ev.x],
        objective=float(ev.objective),
        reachability=float(ev.reachability),
        fitness=float(ev.fitness),
        feasible=bool(ev.feasible),
        seconds=float(ev.seconds),
        estimated=bool(ev.estimated),
    )


class Evaluator(Protocol):
    """Evaluates a generation's designs; results in index order."""

    def map(self, generation: int, X: np.ndarray) -> list[EvalRecord]: ...

    def close(self) -> None: ...


_WORKER_PROBLEM: Problem | None = None
_WORKER_MODE = DEFAULT_MODE


def _init_worker(problem: Problem, mode: str) -> None:
    global _WORKER_PROBLEM, _WORKER_MODE
    _WORKER_PROBLEM, _WORKER_MODE = problem, mode


def _worker_eval(job: tuple[int, int, list[float]]) -> EvalRecord:
    assert _WORKER_PROBLEM is not None
    g, i, x = job
    return evaluate_design(_WORKER_PROBLEM, g, i, x, _WORKER_MODE)


class LocalEvaluator:
    """Evaluations in this process (workers=1) or over a local process pool.

    Each evaluation is a pure function of (problem, design), so the pool's results equal
    the serial ones exactly; they are returned in index order.
    """

    def __init__(self, problem: Problem, mode: str = DEFAULT_MODE, workers: int | None = None):
        self.problem = problem
        self.mode = mode
        self.workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
        self._pool: ProcessPoolExecutor | None = None
        if self.workers > 1:
            # fork: workers inherit the loaded problem and compiled kernels
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=mp.get_context("fork"),
                initializer=_init_worker,
                initargs=(problem, mode),
            )

    def map(self, generation: int, X: np.ndarray) -> list[EvalRecord]:
        jobs = [(generation, i, [float(v) for v in x]) for i, x in enumerate(X)]
        if self._pool is None:
            return [evaluate_design(self.problem, g, i, x, self.mode) for g, i, x in jobs]
        chunk = max(1, math.ceil(len(jobs) / (4 * self.workers)))
        return list(self._pool.map(_worker_eval, jobs, chunksize=chunk))

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> LocalEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class Settings:
    """How a run searches: algorithm, population, generations, seed, reachability mode."""

    algorithm: str = DEFAULT_ALGORITHM
    population: int = DEFAULT_POPULATION
    generations: int = DEFAULT_GENERATIONS
    seed: int = 0
    mode: str = DEFAULT_MODE

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}")
        if self.population < MIN_POPULATION:
            raise ValueError(f"population must be at least {MIN_POPULATION}, got {self.population}")
        if self.generations < 1:
            raise ValueError(f"generations must be at least 1, got {self.generations}")
        if self.seed < 0:
            raise ValueError(f"seed must be non-negative, got {self.seed}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {', '.join(sorted(MODES))}, got {self.mode!r}")

    @classmethod
    def for_problem(
        cls,
        spec: ProblemSpec,
        *,
        algorithm: str | None = None,
        population: int | None = None,
        generations: int | None = None,
        seed: int | None = None,
        mode: str | None = None,
    ) -> Settings:
        """The settings of a run of spec's problem: the values given, else what the problem
        suggests (its file's or its built-in's generations and population), else the
        defaults. Validated, including that the algorithm suits the problem's objective; the
        one place the CLI, the worker and the HTTP API fill in and check run settings."""
        s = cls(
            algorithm=algorithm or DEFAULT_ALGORITHM,
            population=population or spec.population or DEFAULT_POPULATION,
            generations=generations or spec.suggested_generations or DEFAULT_GENERATIONS,
            seed=0 if seed is None else seed,
            mode=mode or DEFAULT_MODE,
        )
        s.check_objective(spec.objective_name)
        return s

    def check_objective(self, objective: str) -> None:
        """ValueError unless this algorithm can optimise the objective (select generation
        screens candidates with a cheap vectorised objective)."""
        if ALGORITHMS[self.algorithm].select and not objective_kind(objective).select_applies:
            cheap = [o.name for o in OBJECTIVES.values() if o.select_applies]
            raise ValueError(
                f"select generation needs a cheap objective; use it with {' or '.join(cheap)} only"
            )


@dataclass
class Run:
    """One optimisation run's full state; see the module docstring."""

    problem: Problem
    settings: Settings
    optimizer_state: dict[str, Any] | None = None
    history: list[GenerationRecord] = field(default_factory=list)
    evaluations: list[EvalRecord] = field(default_factory=list)
    wall_seconds: float = 0.0
    # the optimiser object behind optimizer_state, kept while that state is current: a
    # library optimiser rebuilt from its state replays every told generation, so rebuilding
    # it for each ask and record would make a run's optimiser time grow with the square of
    # its generations
    _live: tuple[dict[str, Any] | None, Optimizer] | None = field(
        default=None, init=False, repr=False, compare=False
    )
    # an optimiser of this run from an earlier generation, whose library object the first
    # rebuild from optimizer_state takes over (Optimizer.from_state's live)
    _adopt: Optimizer | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.settings.check_objective(self.problem.objective)

    def _optimizer(self) -> Optimizer:
        if self._live is not None and self._live[0] is self.optimizer_state:
            return self._live[1]
        if self.optimizer_state is not None:
            opt = Optimizer.from_state(self.optimizer_state, live=self._adopt)
            self._adopt = None
        else:
            s = self.settings
            lo, hi = self.problem.robot.bounds
            opt = make_optimizer(s.algorithm, lo, hi, population=s.population, seed=s.seed)
        self._live = (self.optimizer_state, opt)
        return opt

    @property
    def optimizer(self) -> Optimizer:
        """The optimiser of the run as it stands (after the last ask or record)."""
        return self._optimizer()

    @property
    def generation(self) -> int:
        """The next generation to evaluate (= number of generations recorded)."""
        return len(self.history)

    @property
    def done(self) -> bool:
        return self.generation >= self.settings.generations

    def ask(self) -> np.ndarray:
        """(population, n) designs of the next generation."""
        if self.done:
            raise ValueError("the run has finished all its generations")
        opt = self._optimizer()
        objective = objective_kind(self.problem.objective).vectorised
        return np.asarray(opt.ask(self.generation, objective=objective), dtype=float)

    def record(self, X: np.ndarray, results: list[EvalRecord], eval_seconds: float) -> None:
        """Tell the optimiser this generation's results and append them to the history."""
        g = self.generation
        if len(results) != len(X) or any(r.index != i for i, r in enumerate(results)):
            raise ValueError(f"generation {g} needs {len(X)} results in index order")
        fit = np.array([r.fitness for r in results])
        obj = np.array([r.objective for r in results])
        feas = np.array([r.feasible for r in results])
        opt = self._optimizer()
        try:
            opt.tell(g, np.asarray(X, dtype=float), fit, obj, feas)
        except BaseException:
            self._live = None  # a failed tell may have changed the object: rebuild it
            raise
        self.optimizer_state = opt.state()
        self._live = (self.optimizer_state, opt)
        self.evaluations.extend(results)
        best = self.best_so_far()
        q = np.quantile(fit, [0.0, 0.25, 0.5, 0.75, 1.0])
        self.history.append(
            GenerationRecord(
                generation=g,
                best_x=best.x if best else None,
                best_objective=best.objective if best else None,
                best_reachability=best.reachability if best else None,
                fitness_min=float(q[0]),
                fitness_q25=float(q[1]),
                fitness_median=float(q[2]),
                fitness_q75=float(q[3]),
                fitness_max=float(q[4]),
                n_feasible=int(feas.sum()),
                eval_seconds=float(eval_seconds),
            )
        )

    def best_so_far(self) -> EvalRecord | None:
        """Lowest-objective feasible evaluation so far (ties: the earliest)."""
        i = best_feasible_index(
            [r.objective for r in self.evaluations], [r.feasible for r in self.evaluations]
        )
        return None if i is None else self.evaluations[i]

    def best_infeasible(self) -> EvalRecord | None:
        """Lowest-fitness evaluation so far (ties: the earliest), for a run that found no
        feasible design: the one closest to alpha by the penalty."""
        if not self.evaluations:
            return None
        return min(self.evaluations, key=lambda r: r.fitness)

    def to_state(self, evaluations: bool = True) -> dict[str, Any]:
        """JSON-friendly state: everything needed to resume (not the problem itself). A
        store that keeps the evaluations elsewhere leaves them out."""
        state = {
            "settings": asdict(self.settings),
            "optimizer_state": self.optimizer_state,
            "history": [asdict(h) for h in self.history],
            "wall_seconds": self.wall_seconds,
        }
        if evaluations:
            # a record's fields are numbers and a list of numbers: dataclasses.asdict's deep
            # copy of them cost 0.15 s per save at 2,000 records, between generations
            state["evaluations"] = [{**vars(e), "x": list(e.x)} for e in self.evaluations]
        return state

    @classmethod
    def from_state(
        cls, problem: Problem, state: dict[str, Any], live: Optimizer | None = None
    ) -> Run:
        """The run saved as state. live : the optimiser a process kept from an earlier
        generation of this run (Run.optimizer), taken over so that its work is not redone;
        the run is the same with or without it."""
        run = cls(
            problem=problem,
            settings=Settings(**state["settings"]),
            optimizer_state=state["optimizer_state"],
            history=[GenerationRecord(**h) for h in state["history"]],
            evaluations=[EvalRecord(**e) for e in state["evaluations"]],
            wall_seconds=float(state.get("wall_seconds", 0.0)),
        )
        run._adopt = live
        return run


def run_local(
    run: Run,
    evaluator: Evaluator,
    on_generation: Callable[[Run], None] | None = None,
) -> Run:
    """Drive a run to its last generation with the given evaluator."""
    while not run.done:
        t0 = time.perf_counter()
        X = run.ask()
        results = evaluator.map(run.generation, X)
        dt = time.perf_counter() - t0
        run.record(X, results, dt)
        run.wall_seconds += dt
        if on_generation is not None:
            on_generation(run)
    return run
