"""Optimisers built on the field's libraries behind crdesign's ask/tell interface: the
outside peers (``cma`` CMA-ES, pymoo's GA and DE with their library defaults) and
crdesign's feasibility-ranked, elitist CMA-ES (docs/METHOD.md, "Optimisers").

The libraries keep their search state in Python objects, so the JSON state of these
optimisers holds what was told instead: per generation the fitness, objective and feasibility
values and a digest of the designs. A resumed optimiser rebuilds the library object by
replaying those tells from the seed, checking that every replayed generation asks for
exactly the designs that were told (else the run refuses to resume rather than drift).
Every library call runs with numpy's and Python's global random generators swapped for the
optimiser's own, so runs are deterministic for a seed whatever else the process draws, and a
replayed run equals an uninterrupted one bit for bit.
"""

from __future__ import annotations

import contextlib
import hashlib
import math
import random
from collections.abc import Iterator
from typing import Any, ClassVar, Unpack

import numpy as np

from .base import CommonSettings, Objective, Optimizer, _check_share, _dec, _enc

# sigma0 of the CMA-ES, as a share of each variable's range (the cma documentation's advice:
# about a quarter of the interval the optimum is expected in)
CMA_SIGMA0 = 0.25
# cma-screen samples this many times the population per generation to screen from
SCREEN_BATCH = 10


def feasibility_ranks(
    fitness: np.ndarray, objective: np.ndarray, feasible: np.ndarray
) -> np.ndarray:
    """Ranks 0..m-1 by the feasibility rules: feasible designs first, by objective; then
    infeasible ones by penalty (fitness - objective, i.e. sigma * shortfall), then fitness;
    non-finite values last; ties by index."""
    fit = np.asarray(fitness, dtype=float).reshape(-1)
    obj = np.asarray(objective, dtype=float).reshape(-1)
    feas = np.asarray(feasible, dtype=bool).reshape(-1)
    m = fit.size
    ok = feas & np.isfinite(obj)
    viol = np.where(np.isfinite(fit) & np.isfinite(obj), fit - obj, np.inf)
    finite = np.isfinite(viol)
    primary = np.where(ok, 0, np.where(finite, 1, 2))
    secondary = np.where(ok, obj, np.where(finite, viol, 0.0))
    tertiary = np.where(ok | ~finite, 0.0, fit)
    order = np.lexsort((np.arange(m), tertiary, secondary, primary))
    ranks = np.empty(m, dtype=float)
    ranks[order] = np.arange(m, dtype=float)
    return ranks


def _finite(values: np.ndarray) -> np.ndarray:
    """Non-finite values replaced by a finite value worse than every finite one, for libraries
    that cannot take inf or NaN; the order among finite values is kept."""
    v = np.asarray(values, dtype=float).reshape(-1)
    good = np.isfinite(v)
    worst = float(v[good].max()) if good.any() else 0.0
    return np.where(good, v, worst + 1e6 + abs(worst))


def _digest(X: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(X, dtype=np.float64).tobytes()).hexdigest()[:16]


def _library_seed(seed: int) -> int:
    """A 32-bit library seed derived from the run seed, never 0 (cma reads 0 as "use the
    clock")."""
    s = int(np.random.SeedSequence([seed, 0x5EED]).generate_state(1)[0])
    return s or 1


class LibraryOptimizer(Optimizer):
    """Base of the library optimisers: generation 0 is the shared uniform population (as for
    every algorithm), the library sees only the variables whose bounds differ, and its object
    is rebuilt from the told values by replay (module docstring). Subclasses implement
    ``_start`` (build the library object from generation 0's designs and values), ``_ask``
    and ``_tell`` in the library's coordinates (the free variables)."""

    def __init__(self, lower: Any, upper: Any, **common: Unpack[CommonSettings]) -> None:
        super().__init__(lower, upper, **(common | {"select": False}))
        if common.get("select"):
            raise ValueError(f"{self.algorithm} has no select generation")
        self._free = np.flatnonzero(self.upper > self.lower)
        self._told: list[dict[str, Any]] = []  # per generation: values and the designs' digest
        self._lib: Any = None
        self._lib_told = 0  # generations replayed into _lib
        self._pending: np.ndarray | None = None  # the library's last ask, in its coordinates
        self._np_state: Any = None
        self._py_state: Any = None

    # ---- the library's hooks ----------------------------------------------------------------
    def _start(self, U0: np.ndarray, told: dict[str, np.ndarray]) -> Any:
        raise NotImplementedError

    def _ask(self, lib: Any) -> np.ndarray:
        """The library's candidates of the next generation (population rows, or more for a
        subclass whose _choose picks among them)."""
        raise NotImplementedError

    def _tell(self, lib: Any, idx: np.ndarray, told: dict[str, np.ndarray]) -> None:
        """Tell the library the values of its candidates idx (rows of the last _ask)."""
        raise NotImplementedError

    def _choose(self, X: np.ndarray, objective: Objective | None) -> np.ndarray:
        """Which candidates (rows of X, full designs) make up the generation: all of them."""
        return np.arange(X.shape[0])

    # ---- coordinates ------------------------------------------------------------------------
    def _to_lib(self, X: np.ndarray) -> np.ndarray:
        return np.asarray(X, dtype=float)[:, self._free]

    def _from_lib(self, U: np.ndarray) -> np.ndarray:
        X = np.tile(self.lower, (U.shape[0], 1))
        X[:, self._free] = np.clip(U, self.lower[self._free], self.upper[self._free])
        return X

    # ---- random state -----------------------------------------------------------------------
    @contextlib.contextmanager
    def _own_random(self) -> Iterator[None]:
        """Run library code with this optimiser's global-generator states, then give the
        process its own back."""
        np_saved, py_saved = np.random.get_state(), random.getstate()  # noqa: NPY002
        try:
            if self._np_state is None:
                np.random.seed(_library_seed(self.seed))  # noqa: NPY002
                random.seed(_library_seed(self.seed))
            else:
                np.random.set_state(self._np_state)  # noqa: NPY002
                random.setstate(self._py_state)
            yield
        finally:
            self._np_state, self._py_state = np.random.get_state(), random.getstate()  # noqa: NPY002
            np.random.set_state(np_saved)  # noqa: NPY002
            random.setstate(py_saved)

    def _values(self, k: int) -> dict[str, np.ndarray]:
        t = self._told[k]
        return {
            "fitness": _dec(t["fitness"]),
            "objective": _dec(t["objective"]),
            "feasible": np.array(t["feasible"], dtype=bool),
        }

    def _sync(self) -> Any:
        """The library object with every told generation fed to it: replayed from the seed,
        or from where an adopted object (_adopt) stopped."""
        if self._free.size == 0:
            return None
        if self._lib is not None and self._lib_told == len(self._told):
            return self._lib
        if self._lib is None:
            self._lib_told, self._np_state, self._py_state, self._pending = 0, None, None, None
        with self._own_random():
            for k in range(self._lib_told, len(self._told)):
                if k == 0:
                    X = self.initial_population()
                    if _digest(X) != self._told[0]["digest"]:
                        raise ValueError("state does not replay: generation 0 differs")
                    self._lib = self._start(self._to_lib(X), self._values(0))
                else:
                    # the library's ask of generation k: an adopted object may have made it
                    U = self._ask(self._lib) if self._pending is None else self._pending
                    self._pending = None
                    chosen = self._told[k].get("chosen")
                    idx = np.arange(U.shape[0]) if chosen is None else np.array(chosen, int)
                    if _digest(self._from_lib(U[idx])) != self._told[k]["digest"]:
                        raise ValueError(f"state does not replay: generation {k} differs")
                    self._tell(self._lib, idx, self._values(k))
                self._lib_told = k + 1
        self._pending = None
        return self._lib

    def _candidates(self) -> np.ndarray:
        """The library's pending candidates of the next generation, in its coordinates."""
        lib = self._sync()
        if self._pending is None:
            if self._free.size == 0:
                self._pending = np.zeros((self.population, 0))
            else:
                with self._own_random():
                    self._pending = np.asarray(self._ask(lib), dtype=float)
        return self._pending

    # ---- ask / tell (Optimizer.ask and tell have checked the arguments) ----------------------
    def _propose(self, g: int, objective: Objective | None) -> np.ndarray:
        if g != len(self._told):
            raise RuntimeError(f"ask({g}) after {len(self._told)} told generations")
        X = self._from_lib(self._candidates())
        idx = self._choose(X, objective)
        return X[idx]

    def _learn(
        self, g: int, X: np.ndarray, fit: np.ndarray, obj: np.ndarray, feas: np.ndarray
    ) -> None:
        if g != len(self._told):
            raise RuntimeError(f"tell({g}) after {len(self._told)} told generations")
        record: dict[str, Any] = {
            "fitness": _enc(fit),
            "objective": _enc(obj),
            "feasible": [bool(v) for v in feas],
            "digest": _digest(X),
        }
        idx = None
        if g > 0:
            # which of the library's candidates (replayed if this is a fresh object) X holds
            C = self._from_lib(self._candidates())
            rows = {C[i].tobytes(): i for i in range(C.shape[0] - 1, -1, -1)}
            found = [rows.get(x.tobytes()) for x in X]
            if any(i is None for i in found) or len(set(found)) != len(found):
                raise ValueError(f"tell({g}) needs the designs ask({g}) gave")
            idx = np.array(found, dtype=int)
            if not np.array_equal(idx, np.arange(C.shape[0])):
                record["chosen"] = [int(i) for i in idx]
        values = {"fitness": fit, "objective": obj, "feasible": feas}
        lib = None if g == 0 else self._sync()
        if self._free.size > 0:
            with self._own_random():
                if g == 0:
                    lib = self._start(self._to_lib(X), values)
                else:
                    assert idx is not None
                    self._tell(lib, idx, values)
        self._lib, self._lib_told, self._pending = lib, g + 1, None
        self._told.append(record)
        self._update_best(g, X, obj, feas)

    # ---- state ------------------------------------------------------------------------------
    def _extra_state(self) -> dict[str, Any] | None:
        return {"told": list(self._told)}  # a copy: later tells must not change this state

    def _load_extra(self, extra: dict[str, Any] | None) -> None:
        self._told = [] if extra is None else list(extra["told"])
        self._lib, self._lib_told, self._pending = None, 0, None

    def _adopt(self, live: Optimizer) -> None:
        """Take over live's library object, its random states and its pending ask if live is
        this run's optimiser told a prefix of this one's generations; _sync then replays only
        the generations live lacks. live loses them (it would rebuild if used again)."""
        if (
            type(live) is not type(self)
            or not isinstance(live, LibraryOptimizer)
            or live._lib is None
            or live._lib_told != len(live._told)
            or live._told != self._told[: len(live._told)]
            or (live.seed, live.population, live._params())
            != (self.seed, self.population, self._params())
            or not (
                np.array_equal(live.lower, self.lower) and np.array_equal(live.upper, self.upper)
            )
        ):
            return
        self._lib, self._lib_told, self._pending = live._lib, live._lib_told, live._pending
        self._np_state, self._py_state = live._np_state, live._py_state
        live._lib, live._lib_told, live._pending = None, 0, None


def linquad_rows(tf: Any, Y: np.ndarray) -> np.ndarray:
    """cma's BoxConstraintsLinQuadTransformation applied to every row of Y at once: the
    library's own per-solution arithmetic (the same operations in the same order, so the
    same bits), for a whole population instead of one solution per call."""
    lb, ub, al, au = (np.broadcast_to(v, Y.shape) for v in (tf._lb, tf._ub, tf._al, tf._au))
    y = np.array(Y, dtype=float)
    idx = (y < lb - 2 * al - (ub - lb) / 2.0) | (y > ub + 2 * au + (ub - lb) / 2.0)
    if idx.any():
        r = 2 * (ub[idx] - lb[idx] + al[idx] + au[idx])  # period
        s = lb[idx] - 2 * al[idx] - (ub[idx] - lb[idx]) / 2.0  # start
        y[idx] -= r * ((y[idx] - s) // r)  # shift
    idx = y > ub + au
    y[idx] -= 2 * (y[idx] - ub[idx] - au[idx])
    idx = y < lb - al
    y[idx] += 2 * (lb[idx] - al[idx] - y[idx])
    idx = y < lb + al
    y[idx] = lb[idx] + (y[idx] - (lb[idx] - al[idx])) ** 2 / 4 / al[idx]
    idx = y > ub - au
    y[idx] = ub[idx] - (y[idx] - (ub[idx] + au[idx])) ** 2 / 4 / au[idx]
    return y


def _batch_bounds(es: Any) -> None:
    """Make es.ask map its samples into the bounds in one vectorised pass.

    cma's ask maps each sample through the bound transformation in its own Python call,
    about 25 us per sample: 25 ms for each of cma-screen's 1,000-sample asks, and a resumed
    run (or the service, which rebuilds the optimiser for each generation) replays every
    ask. Here ask_geno transforms its whole population with linquad_rows and the per-sample
    repair returns those rows: the same values, and the same object where the library leaves
    a sample unchanged. Any other call of repair goes to the library's own."""
    import cma.boundary_handler as bh
    import cma.transformations as tr

    handler = es.boundary_handler
    if (
        type(handler) is not bh.BoundTransform
        or type(handler.bounds_tf) is not tr.BoxConstraintsLinQuadTransformation
        or not es.gp.isidentity
    ):
        return  # not the configuration linquad_rows reproduces: keep the library's path
    tf, own_repair, own_ask_geno = handler.bounds_tf, handler.repair, es.ask_geno
    done: dict[bytes, np.ndarray | None] = {}  # a sample's bytes -> its row (None: unchanged)

    def ask_geno(*args: Any, **kwargs: Any) -> Any:
        pop = own_ask_geno(*args, **kwargs)
        done.clear()
        G = np.asarray(pop)
        if G.ndim != 2 or G.dtype != np.float64 or G.shape[0] == 0:
            return pop
        if tf._lb is None or len(tf._lb) != G.shape[1]:
            tf.initialize(G.shape[1])
        Y = linquad_rows(tf, G)
        inner = ~np.any((G < tf._lb + tf._al) | (G > tf._ub - tf._au), axis=1)
        for g, y, same in zip(G, Y, inner, strict=True):
            done[g.tobytes()] = None if same else y
        return pop

    def repair(x: Any, copy_if_changed: bool = True) -> Any:
        if copy_if_changed and isinstance(x, np.ndarray) and x.dtype == np.float64:
            key = x.tobytes()
            if key in done:
                y = done[key]
                return x if y is None else y.copy()
        return own_repair(x, copy_if_changed)

    es.ask_geno = ask_geno
    handler.repair = repair


class CMAES(LibraryOptimizer):
    """The ``cma`` package's CMAEvolutionStrategy with its defaults except popsize =
    population and the bounds; it minimises the penalty fitness. Variables are scaled to
    [0, 1] (the package's advice for variables of different ranges); the search starts at
    generation 0's fittest design with sigma0 = CMA_SIGMA0."""

    algorithm: ClassVar[str] = "cma-es"
    name = "cma-es"

    def _options(self) -> dict[str, Any]:
        return {
            "popsize": self.population,
            "bounds": [0.0, 1.0],
            "seed": _library_seed(self.seed),
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }

    def _scale(self, U: np.ndarray) -> np.ndarray:
        lo, hi = self.lower[self._free], self.upper[self._free]
        return (U - lo) / (hi - lo)

    def _unscale(self, Z: np.ndarray) -> np.ndarray:
        lo, hi = self.lower[self._free], self.upper[self._free]
        return lo + np.clip(Z, 0.0, 1.0) * (hi - lo)

    def _ranking_values(self, told: dict[str, np.ndarray]) -> np.ndarray:
        return _finite(told["fitness"])

    def _start(self, U0: np.ndarray, told: dict[str, np.ndarray]) -> Any:
        import cma

        best = int(np.argmin(self._ranking_values(told)))
        x0 = self._scale(U0[best : best + 1])[0]
        es = cma.CMAEvolutionStrategy(x0, CMA_SIGMA0, self._options())
        es._crdesign_asked = None
        _batch_bounds(es)
        return es

    def _ask(self, lib: Any) -> np.ndarray:
        Z = np.array(lib.ask(), dtype=float)
        lib._crdesign_asked = Z
        return self._unscale(Z)

    def _tell(self, lib: Any, idx: np.ndarray, told: dict[str, np.ndarray]) -> None:
        lib.tell(list(lib._crdesign_asked[idx]), self._ranking_values(told).tolist())


class FeasibleCMA(CMAES):
    """crdesign's CMA-ES for reachability-constrained design: the ``cma`` package's CMA-ES
    (as ``cma-es``) ranking each generation by the feasibility rules instead of the penalty
    fitness (feasible designs by objective, then infeasible ones by shortfall), recombining
    the best ``parents`` share of each generation (cma's CMA_mu; the package's default is
    half, 0.2 pushes harder towards the shortest feasible designs), with elitism: the best
    design found so far (by the same rules) is injected into every generation, so the
    search distribution keeps sampling around it."""

    algorithm: ClassVar[str] = "cma-feasible"
    name = "cma-feasible"

    def __init__(
        self, lower: Any, upper: Any, *, parents: float = 0.2, **common: Unpack[CommonSettings]
    ) -> None:
        super().__init__(lower, upper, **common)
        self.parents = _check_share("parents", parents)

    def _params(self) -> dict[str, Any]:
        return {"parents": self.parents}

    def _options(self) -> dict[str, Any]:
        # the share of the ranked generation recombined into the new mean (cma's CMA_mu;
        # its default is half the population)
        mu = max(1, min(self.population // 2, round(self.parents * self.population)))
        return super()._options() | {"CMA_mu": mu}

    def _ranking_values(self, told: dict[str, np.ndarray]) -> np.ndarray:
        return feasibility_ranks(told["fitness"], told["objective"], told["feasible"])

    def _start(self, U0: np.ndarray, told: dict[str, np.ndarray]) -> Any:
        es = super()._start(U0, told)
        self._remember(es, U0, told)
        return es

    def _remember(self, es: Any, U: np.ndarray, told: dict[str, np.ndarray]) -> None:
        """Keep the best design so far (feasibility rules) on the library object."""
        fit, obj, feas = told["fitness"], told["objective"], told["feasible"]
        i = int(np.argmin(feasibility_ranks(fit, obj, feas)))
        if feas[i] and math.isfinite(obj[i]):
            key: tuple[float, ...] = (0.0, float(obj[i]))
        elif math.isfinite(fit[i]) and math.isfinite(obj[i]):
            key = (1.0, float(fit[i] - obj[i]), float(fit[i]))
        else:
            key = (2.0,)
        if getattr(es, "_crdesign_elite", None) is None or key < es._crdesign_elite_key:
            es._crdesign_elite = U[i].copy()
            es._crdesign_elite_key = key

    def _inject_elite(self, lib: Any) -> None:
        """The best design so far becomes the next ask's first sample (as a genotype that
        the bound transformation maps back onto it)."""
        z = self._scale(lib._crdesign_elite[None])[0]
        lib.inject([lib.boundary_handler.inverse(z)], force=True)

    def _with_elite(self, lib: Any, U: np.ndarray) -> np.ndarray:
        U[0] = lib._crdesign_elite  # exactly, not up to the transformation's rounding
        return U

    def _ask(self, lib: Any) -> np.ndarray:
        self._inject_elite(lib)
        return self._with_elite(lib, super()._ask(lib))

    def _tell(self, lib: Any, idx: np.ndarray, told: dict[str, np.ndarray]) -> None:
        super()._tell(lib, idx, told)
        self._remember(lib, self._unscale(lib._crdesign_asked[idx]), told)


class _Pymoo(LibraryOptimizer):
    """A pymoo single-objective algorithm through pymoo's ask/tell interface, minimising the
    penalty fitness, with pymoo's defaults except pop_size = population and generation 0
    given as its initial sampling."""

    def _algorithm(self, X0: np.ndarray) -> Any:
        raise NotImplementedError

    def _start(self, U0: np.ndarray, told: dict[str, np.ndarray]) -> Any:
        from pymoo.core.problem import Problem
        from pymoo.core.termination import NoTermination

        lo, hi = self.lower[self._free], self.upper[self._free]
        problem = Problem(n_var=int(self._free.size), n_obj=1, xl=lo, xu=hi)
        alg = self._algorithm(U0)
        alg.setup(
            problem, termination=NoTermination(), seed=_library_seed(self.seed), verbose=False
        )
        pop = alg.ask()
        if not np.array_equal(pop.get("X"), U0):
            raise AssertionError("pymoo's first ask is not the given initial population")
        self._pymoo_tell(alg, pop, told)
        return alg

    def _pymoo_tell(self, alg: Any, pop: Any, told: dict[str, np.ndarray]) -> None:
        from pymoo.core.evaluator import Evaluator
        from pymoo.problems.static import StaticProblem

        F = _finite(told["fitness"]).reshape(-1, 1)
        Evaluator().eval(StaticProblem(alg.problem, F=F), pop)
        alg.tell(infills=pop)

    def _ask(self, lib: Any) -> np.ndarray:
        pop = lib.ask()
        lib._crdesign_pop = pop
        return np.array(pop.get("X"), dtype=float)

    def _tell(self, lib: Any, idx: np.ndarray, told: dict[str, np.ndarray]) -> None:
        self._pymoo_tell(lib, lib._crdesign_pop[idx], told)


class PymooGA(_Pymoo):
    """pymoo's single-objective GA (tournament selection, SBX, polynomial mutation, survival of
    the fittest, duplicates eliminated) with its defaults."""

    algorithm: ClassVar[str] = "pymoo-ga"
    name = "pymoo-ga"

    def _algorithm(self, X0: np.ndarray) -> Any:
        from pymoo.algorithms.soo.nonconvex.ga import GA

        return GA(pop_size=self.population, sampling=X0)


class PymooDE(_Pymoo):
    """pymoo's differential evolution with its defaults (DE/best/1/bin, F 0.5, CR 0.2)."""

    algorithm: ClassVar[str] = "pymoo-de"
    name = "pymoo-de"

    def _algorithm(self, X0: np.ndarray) -> Any:
        from pymoo.algorithms.soo.nonconvex.de import DE

        return DE(pop_size=self.population, sampling=X0)


class ScreenedCMA(FeasibleCMA):
    """``cma-feasible`` with select generation where the objective is cheap (the total
    length): each generation the CMA-ES samples SCREEN_BATCH times the population, and the
    generation is the best design so far followed by the first samples whose objective is
    strictly below the best feasible one, filled up with the next samples if too few pass.
    No sample that cannot improve the best feasible design is evaluated while enough can.
    Without a cheap objective, or before any feasible design, nothing is screened."""

    algorithm: ClassVar[str] = "cma-screen"
    name = "cma-screen"

    def __init__(
        self,
        lower: Any,
        upper: Any,
        *,
        parents: float = 0.5,
        screened: float = 1.0,
        **common: Unpack[CommonSettings],
    ) -> None:
        super().__init__(lower, upper, parents=parents, **common)
        self.screened = _check_share("screened", screened)

    def _params(self) -> dict[str, Any]:
        return super()._params() | {"screened": self.screened}

    def _ask(self, lib: Any) -> np.ndarray:
        self._inject_elite(lib)
        Z = np.array(lib.ask(SCREEN_BATCH * self.population), dtype=float)
        lib._crdesign_asked = Z
        return self._with_elite(lib, self._unscale(Z))

    def _choose(self, X: np.ndarray, objective: Objective | None) -> np.ndarray:
        P = self.population
        if objective is None or not math.isfinite(self.f_best):
            return np.arange(P)
        f = np.asarray(objective(X[1:]), dtype=float).reshape(-1)
        k = round(self.screened * (P - 1))  # places for screened samples
        passed = 1 + np.flatnonzero(f < self.f_best)[:k]
        rest = np.setdiff1d(np.arange(1, X.shape[0]), passed)  # in sample order
        return np.concatenate([[0], passed, rest])[:P]
