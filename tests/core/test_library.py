"""The library optimisers: each peer equals a direct loop over its library, the feasibility
ranking, isolation of the global random generators, and refusing a state that does not replay."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.optim import ALGORITHMS, DEFAULT_ALGORITHM, Optimizer, feasibility_ranks, make
from core.optim.library import CMA_SIGMA0, _library_seed

LO = np.array([-5.0, 0.0, 1.0, -2.0])
HI = np.array([5.0, 10.0, 3.0, 2.0])
PEERS = [a for a in ALGORITHMS if ALGORITHMS[a].peer]


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((np.asarray(X) - 0.3) ** 2, axis=1)


def drive(opt: Optimizer, gens: int) -> list[np.ndarray]:
    out = []
    for g in range(gens):
        X = opt.ask(g)
        f = sphere(X)
        opt.tell(g, X, f, f, np.ones(len(f), dtype=bool))
        out.append(X)
    return out


def test_the_peers_are_the_three_libraries_and_the_default_is_registered():
    assert PEERS == ["cma-es", "pymoo-ga", "pymoo-de"]
    assert DEFAULT_ALGORITHM in ALGORITHMS and not ALGORITHMS[DEFAULT_ALGORITHM].peer


def test_cma_es_equals_a_direct_cma_loop():
    import cma

    ours = drive(make("cma-es", LO, HI, population=12, seed=4), 5)
    # the same search written against cma directly: variables scaled to [0, 1], started at
    # generation 0's fittest design
    X0 = ours[0]
    scale = HI - LO
    x0 = (X0[np.argmin(sphere(X0))] - LO) / scale
    state = np.random.get_state()  # noqa: NPY002
    es = cma.CMAEvolutionStrategy(x0, CMA_SIGMA0, {
        "popsize": 12, "bounds": [0, 1], "seed": _library_seed(4),
        "verbose": -9, "verb_log": 0, "verb_disp": 0,
    })  # fmt: skip
    for X in ours[1:]:
        Z = np.array(es.ask())
        want = LO + np.clip(Z, 0, 1) * scale
        np.testing.assert_array_equal(X, want)
        es.tell(list(Z), sphere(want).tolist())
    np.random.set_state(state)  # noqa: NPY002


@pytest.mark.parametrize("name", ["pymoo-ga", "pymoo-de"])
def test_pymoo_peers_equal_a_direct_pymoo_loop(name):
    from pymoo.algorithms.soo.nonconvex.de import DE
    from pymoo.algorithms.soo.nonconvex.ga import GA
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem
    from pymoo.core.termination import NoTermination
    from pymoo.problems.static import StaticProblem

    ours = drive(make(name, LO, HI, population=12, seed=7), 5)
    problem = Problem(n_var=4, n_obj=1, xl=LO, xu=HI)
    alg = (GA if name == "pymoo-ga" else DE)(pop_size=12, sampling=ours[0])
    alg.setup(problem, termination=NoTermination(), seed=_library_seed(7), verbose=False)
    for X in ours:
        pop = alg.ask()
        np.testing.assert_array_equal(pop.get("X"), X)
        Evaluator().eval(StaticProblem(problem, F=sphere(X).reshape(-1, 1)), pop)
        alg.tell(infills=pop)


@pytest.mark.parametrize("name", [*PEERS, "cma-feasible"])
def test_global_random_generators_are_neither_used_nor_disturbed(name):
    a = make(name, LO, HI, population=10, seed=3)
    b = make(name, LO, HI, population=10, seed=3)
    np.random.seed(1)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    xa = drive(a, 4)
    after = np.random.get_state()[1]  # noqa: NPY002
    np.testing.assert_array_equal(before, after)
    # draws of the process between the generations change nothing
    out = []
    for g in range(4):
        np.random.random(5)  # noqa: NPY002
        X = b.ask(g)
        f = sphere(X)
        b.tell(g, X, f, f, np.ones(len(f), dtype=bool))
        out.append(X)
    for x, y in zip(xa, out, strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_state_that_does_not_replay_is_refused():
    opt = make("pymoo-de", LO, HI, population=10, seed=3)
    drive(opt, 3)
    state = json.loads(json.dumps(opt.state()))
    state["extra"]["told"][1]["digest"] = "0" * 16
    with pytest.raises(ValueError, match="generation 1 differs"):
        Optimizer.from_state(state).ask(3)
    fresh = make("cma-es", LO, HI, population=10, seed=3)
    X = fresh.ask(0)
    fresh.tell(0, X, sphere(X), sphere(X), np.ones(10, dtype=bool))
    with pytest.raises(ValueError, match=r"needs the designs ask\(1\) gave"):
        fresh.tell(1, X, sphere(X), sphere(X), np.ones(10, dtype=bool))


LIBRARY = ["cma-feasible", "cma-screen", *PEERS]


def chained(name: str, gens: int, lag: int | None, seed: int = 4) -> tuple[list, int]:
    """A run as the service records it: generation g's tell and g + 1's ask on an optimiser
    rebuilt from the state after g - 1, taking over the one left lag generations before
    (lag 1: the same process recorded the previous generation; None: a fresh process each
    time). Returns (the asks, how many rebuilds took a library object over)."""
    opt = make(name, LO, HI, population=12, seed=seed)
    X, out, left, adopted, state = opt.ask(0), [], {}, 0, {}
    for g in range(gens):
        out.append(X)
        if g > 0:
            live = None if lag is None else left.get(g - lag)
            lib = getattr(live, "_lib", None)
            opt = Optimizer.from_state(state, live=live)
            adopted += lib is not None and opt._lib is lib
        opt.tell(g, X, sphere(X), sphere(X), np.ones(12, dtype=bool))
        state = json.loads(json.dumps(opt.state()))  # as saved, before the next ask
        X = opt.ask(g + 1, objective=sphere)
        left[g] = opt
    return out, adopted


@pytest.mark.parametrize("name", LIBRARY)
def test_a_rebuild_that_takes_over_a_live_optimiser_equals_a_rebuild_and_the_whole_run(name):
    ref = make(name, LO, HI, population=12, seed=4)
    want = []
    for g in range(6):
        X = ref.ask(g, objective=sphere)
        ref.tell(g, X, sphere(X), sphere(X), np.ones(12, dtype=bool))
        want.append(X)
    for lag, takes in ((1, 5), (2, 4), (None, 0)):
        got, adopted = chained(name, 6, lag)
        assert adopted == takes, lag  # lag 2: the first rebuild has nothing to take over
        for x, y in zip(want, got, strict=True):
            np.testing.assert_array_equal(x, y)


def test_an_optimiser_of_another_run_is_not_taken_over():
    mine = make("cma-screen", LO, HI, population=12, seed=4)
    other = make("cma-screen", LO, HI, population=12, seed=5)
    for opt in (mine, other):
        X = opt.ask(0)
        opt.tell(0, X, sphere(X), sphere(X), np.ones(12, dtype=bool))
        opt.ask(1, objective=sphere)
    lib = other._lib
    back = Optimizer.from_state(json.loads(json.dumps(mine.state())), live=other)
    assert other._lib is lib and back._lib is None  # nothing taken: rebuilt from the seed
    np.testing.assert_array_equal(back.ask(1, objective=sphere), mine.ask(1, objective=sphere))


def test_peers_have_no_select_generation():
    for name in PEERS:
        with pytest.raises(ValueError, match="no select generation"):
            make(name, LO, HI, select=True)


def test_feasibility_ranks():
    fit = np.array([10.0, 12.0, 9.0, 14.0, np.inf, 11.0, 9.5])
    obj = np.array([10.0, 12.0, 8.0, 9.0, np.nan, 11.0, 9.5])
    feas = np.array([True, True, False, False, False, True, False])
    # feasible by objective (0, 5, 1), then infeasible by penalty fit - obj (6: 0, 2: 1,
    # 3: 5), the failed evaluation last
    want_order = [0, 5, 1, 6, 2, 3, 4]
    ranks = feasibility_ranks(fit, obj, feas)
    assert list(np.argsort(ranks)) == want_order
    assert sorted(ranks) == list(range(7))


def test_default_keeps_the_best_design_so_far_in_every_generation():
    opt = make("cma-feasible", LO, HI, population=10, seed=5)
    best = None
    for g in range(5):
        X = opt.ask(g)
        if g > 0:
            np.testing.assert_array_equal(X[0], best)
        f = sphere(X)
        opt.tell(g, X, f, f, np.ones(len(f), dtype=bool))
        i = int(np.argmin(f))
        if best is None or f[i] < sphere(best[None])[0]:
            best = X[i]


def below_best(screen: bool) -> tuple[int, list[np.ndarray]]:
    """cma-screen's designs of generations 1..5 below the best feasible objective at their
    ask, given the cheap objective (screen) or not."""
    opt = make("cma-screen", LO, HI, population=30, seed=6)
    below, gens = 0, []
    for g in range(6):
        X = opt.ask(g, sphere if screen else None)
        f = sphere(X)
        if g > 0:
            assert f[0] == opt.f_best  # the best design so far comes first, exactly
            b = f[1:] < opt.f_best
            gens.append(b)
            below += int(b.sum())
        opt.tell(g, X, f, f, f < 20.0)
    return below, gens


def test_screened_cma_evaluates_only_designs_that_can_improve_the_best_feasible():
    screened, gens = below_best(True)
    plain, _ = below_best(False)
    assert screened > 3 * plain  # measured: 30 against 6
    for b in gens:
        # those below first; the rest fill up only when too few of the batch were below
        assert np.all(np.diff(b.astype(int)) <= 0)
    # without a cheap objective nothing is screened: the first samples are the generation,
    # the same as cma-feasible's with as many parents (numpy draws the batch's rows in order)
    a = make("cma-screen", LO, HI, population=10, seed=6)
    b = make("cma-feasible", LO, HI, population=10, seed=6, parents=0.5)
    np.testing.assert_array_equal(drive(a, 2)[1], drive(b, 2)[1])


def test_cma_settings_are_checked_and_kept_in_the_state():
    with pytest.raises(ValueError, match=r"parents must be in \(0, 1\]"):
        make("cma-feasible", LO, HI, parents=0.0)
    with pytest.raises(ValueError, match=r"screened must be in \(0, 1\]"):
        make("cma-screen", LO, HI, screened=1.5)
    opt = make("cma-screen", LO, HI, population=10, seed=1, parents=0.2, screened=0.5)
    assert opt._options()["CMA_mu"] == 2
    back = Optimizer.from_state(json.loads(json.dumps(opt.state())))
    assert (back.parents, back.screened) == (0.2, 0.5)


def test_the_vectorised_bound_transformation_equals_cma_per_sample():
    """linquad_rows is cma's own per-solution bound transformation over a whole population:
    bit for bit, inside, near and far outside the bounds (the periodic shift)."""
    import cma.transformations as tr

    from core.optim.library import linquad_rows

    tf = tr.BoxConstraintsLinQuadTransformation([[0.0, 1.0], [0.0, 1.0], [-2.0, 5.0]])
    rng = np.random.default_rng(3)
    Y = np.concatenate([rng.uniform(-0.1, 1.1, (500, 3)), rng.normal(0.5, 4.0, (500, 3)),
                        [[0.0, 1.0, -2.0], [1e6, -1e6, 12.0]]])  # fmt: skip
    tf.initialize(3)
    want = np.array([tf(y.copy()) for y in Y])
    np.testing.assert_array_equal(linquad_rows(tf, Y), want)
    assert np.all((want >= [0, 0, -2]) & (want <= [1, 1, 5]))


def test_batched_asks_equal_cma_own_asks():
    """The optimisers' cma objects (with _batch_bounds) ask exactly what cma's own ask gives,
    injected elite included, generation after generation."""
    import cma

    from core.optim.library import _batch_bounds

    opts = {"popsize": 20, "bounds": [0.0, 1.0], "seed": 5, "verbose": -9, "verb_log": 0,
            "verb_disp": 0}  # fmt: skip
    state = np.random.get_state()  # noqa: NPY002
    ours, plain = (cma.CMAEvolutionStrategy([0.9, 0.05, 0.5], 0.4, opts) for _ in range(2))
    _batch_bounds(ours)
    for g in range(6):
        got = []
        for es in (ours, plain):
            np.random.seed(100 + g)  # noqa: NPY002
            es.inject([es.boundary_handler.inverse(np.array([0.99, 0.0, 0.5]))], force=True)
            Z = np.array(es.ask(200))
            got.append(Z)
            es.tell(list(Z[:20]), np.sum((Z[:20] - 0.97) ** 2, axis=1).tolist())
        np.testing.assert_array_equal(got[0], got[1])
        assert np.any((got[0] < 0.01) | (got[0] > 0.99))  # some samples were transformed
    np.testing.assert_array_equal(ours.mean, plain.mean)
    np.random.set_state(state)  # noqa: NPY002
