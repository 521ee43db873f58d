"""Optimisers: EDA model, clipping, select generation, SBX/mutation, determinism, convergence."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from core.optim import (
    ALGORITHMS,
    EDA,
    GA,
    Optimizer,
    best_feasible,
    make,
    penalty_fitness,
    polynomial_mutation,
    polynomial_mutation_values,
    sbx,
    sbx_children,
    truncation_size,
)

ALL = tuple(ALGORITHMS)  # the paper's four, the outside peers and crdesign's default
LO7 = -5.0 * np.ones(7)
HI7 = 5.0 * np.ones(7)


def sphere(X: np.ndarray) -> np.ndarray:
    return np.sum((np.asarray(X) - 0.3) ** 2, axis=1)


def tell_sphere(opt: Optimizer, g: int, X: np.ndarray) -> None:
    f = sphere(X)
    opt.tell(g, X, f, f, np.ones(len(f), dtype=bool))


class CountingObjective:
    """Sphere objective that records every row it is asked to evaluate, in order."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []

    def __call__(self, X: np.ndarray) -> np.ndarray:
        self.rows.append(np.array(X))
        return sphere(X)

    @property
    def calls(self) -> int:
        return sum(len(r) for r in self.rows)

    def seen(self) -> np.ndarray:
        return np.concatenate(self.rows, axis=0)


# ---------------------------------------------------------------------------- fitness helpers
def test_penalty_fitness_percent_units():
    f = penalty_fitness([100.0, 100.0, 50.0], [0.95, 0.90, 1.0], 95.0, 0.33)
    assert f == pytest.approx([100.0, 100.0 + 0.33 * 5.0, 50.0], abs=1e-9)
    # a scalar call broadcasts too
    assert float(penalty_fitness(10.0, 0.0, 95.0, 0.33)) == pytest.approx(10.0 + 0.33 * 95.0)


def test_best_feasible_lowest_feasible_objective_ties_and_none():
    X = np.arange(10.0).reshape(5, 2)
    obj = np.array([1.0, 0.5, 0.5, 0.1, np.nan])
    feas = np.array([True, True, True, False, True])
    x, f = best_feasible(X, obj, feas)
    assert f == 0.5
    np.testing.assert_array_equal(x, X[1])  # tie 1 vs 2: lowest index; 3 infeasible; nan ignored
    assert best_feasible(X, obj, np.zeros(5, dtype=bool)) == (None, math.inf)


def test_truncation_size_rounding():
    assert truncation_size(100, 0.5) == 50
    assert truncation_size(100, 0.3) == 30
    assert truncation_size(7, 0.5) == 4
    assert truncation_size(3, 0.01) == 1
    assert truncation_size(10, 1.0) == 10


# ---------------------------------------------------------------------------- EDA model
def test_eda_fits_mean_and_population_std_of_the_known_elite():
    rng = np.random.default_rng(123)
    X = rng.uniform(-1.0, 1.0, size=(10, 3))
    fitness = np.array([9.0, 0.0, 8.0, 1.0, 7.0, 2.0, 6.0, 3.0, 5.0, 4.0])
    opt = EDA(-np.ones(3), np.ones(3), population=10)
    opt.tell(0, X, fitness, fitness, np.ones(10, dtype=bool))
    elite = X[[1, 3, 5, 7, 9]]
    np.testing.assert_array_equal(opt.elite, elite)
    np.testing.assert_array_equal(opt.mean_, elite.mean(axis=0))
    np.testing.assert_array_equal(opt.std_, elite.std(axis=0, ddof=0))
    assert not np.allclose(opt.std_, elite.std(axis=0, ddof=1))


def test_ranking_is_stable_and_puts_nan_last():
    X = np.arange(12.0).reshape(6, 2)
    fitness = np.array([np.nan, 1.0, 0.0, 1.0, 1.0, 0.0])
    opt = EDA([0, 0], [20, 20], population=6)
    opt.tell(0, X, fitness, fitness, np.ones(6, dtype=bool))
    # order: 2, 5 (0.0, by index), then 1, 3, 4 (1.0, by index), nan last; keep 3
    np.testing.assert_array_equal(opt.elite, X[[2, 5, 1]])


def test_eda_samples_match_the_model_for_a_large_population():
    n_pop = 200_000
    elite = np.array([[0.0, 10.0, -3.0], [2.0, 14.0, -3.5], [1.0, 6.0, -2.5]])
    fitness = np.zeros(3)
    opt = EDA(-100 * np.ones(3), 100 * np.ones(3), population=n_pop, truncation=1.0)
    opt.tell(0, elite, fitness, fitness, np.ones(3, dtype=bool))
    X = opt.ask(1)
    assert X.shape == (n_pop, 3)
    mu, sd = opt.mean_, opt.std_
    assert mu is not None and sd is not None
    # bounds are > 20 sd away, so clipping is negligible; 5 standard errors of the mean and of
    # the standard deviation (sd / sqrt(2 N) for a normal) as the tolerance
    assert np.all(np.abs(X.mean(axis=0) - mu) < 5 * sd / math.sqrt(n_pop))
    assert np.all(np.abs(X.std(axis=0) - sd) < 5 * sd / math.sqrt(2 * n_pop))


@pytest.mark.parametrize("at", ["lower", "upper"])
def test_eda_samples_are_clipped_when_the_mean_sits_at_a_bound(at):
    lo, hi = np.array([0.0, -1.0]), np.array([5.0, 1.0])
    # elite column 0 averages exactly to the bound with sd 1; column 1 is centred
    col0 = [-1.0, 1.0] if at == "lower" else [4.0, 6.0]
    elite = np.array([[col0[0], -0.5], [col0[1], 0.5]])
    opt = EDA(lo, hi, population=20_000, truncation=1.0)
    opt.tell(0, elite, np.zeros(2), np.zeros(2), np.ones(2, dtype=bool))
    assert opt.mean_ is not None
    assert opt.mean_[0] == (lo[0] if at == "lower" else hi[0])
    X = opt.ask(1)
    assert np.all(X >= lo) and np.all(X <= hi)
    # about half the samples fall outside and are clipped onto the bound (not resampled)
    on_bound = np.mean(X[:, 0] == (lo[0] if at == "lower" else hi[0]))
    assert 0.45 < on_bound < 0.55


# ---------------------------------------------------------------------------- select generation
def _told(name: str, f_best_design: float | None, **kw) -> Optimizer:
    """An optimiser after one tell of its initial population, with a chosen f_best."""
    opt = make(name, LO7, HI7, population=100, seed=3, **kw)
    X = opt.ask(0, sphere)
    f = sphere(X)
    feas = np.zeros(len(f), dtype=bool)
    obj = f.copy()
    if f_best_design is not None:
        feas[0] = True
        obj[0] = f_best_design
    opt.tell(0, X, f, obj, feas)
    return opt


@pytest.mark.parametrize("name", ["eda-select", "ga-select"])
def test_select_accepts_everything_untested_before_any_feasible_design(name):
    opt = _told(name, None)
    plain = _told(name.removesuffix("-select"), None)
    assert opt.f_best == math.inf
    count = CountingObjective()
    X = opt.ask(1, count)
    assert count.calls == 0 and opt.last_tries == 0
    np.testing.assert_array_equal(X, plain.ask(1))


@pytest.mark.parametrize("name", ["eda-select", "ga-select"])
def test_select_accepts_only_strict_improvements_in_candidate_order(name):
    opt = _told(name, 20.0)
    assert opt.f_best == 20.0
    count = CountingObjective()
    X = opt.ask(1, count)
    assert X.shape == (100, 7)
    assert opt.last_accepted == 100
    assert np.all(sphere(X) < 20.0)
    # exact try accounting: the accepted designs are the first 100 candidates with f < f_best
    # in the order tested, and last_tries is the position of the 100th of them
    seen = count.seen()
    ok = np.flatnonzero(sphere(seen) < 20.0)
    np.testing.assert_array_equal(X, seen[ok[:100]])
    assert opt.last_tries == ok[99] + 1
    assert opt.last_tries > 100  # some candidates were rejected
    assert count.calls <= opt.max_tries


@pytest.mark.parametrize("name", ["eda-select", "ga-select"])
def test_select_try_limit_then_fill_normally(name):
    # f_best = 12: a few candidates pass, far fewer than 100 within 150 tries
    opt = _told(name, 12.0, max_tries=150)
    count = CountingObjective()
    X = opt.ask(1, count)
    assert count.calls == 150 and opt.last_tries == 150
    seen = count.seen()
    ok = np.flatnonzero(sphere(seen) < 12.0)
    assert 0 < opt.last_accepted == ok.size < 100
    np.testing.assert_array_equal(X[: opt.last_accepted], seen[ok])
    # the rest are filled without the test: the same draws as a plain ask would continue with
    filled = X[opt.last_accepted :]
    assert filled.shape == (100 - opt.last_accepted, 7)
    assert np.any(sphere(filled) >= 12.0)
    assert np.all(X >= LO7) and np.all(X <= HI7)


@pytest.mark.parametrize("name", ["eda-select", "ga-select"])
def test_select_never_accepts_equal_objective(name):
    opt = _told(name, 7.0, max_tries=500)
    calls = []

    def equal(X: np.ndarray) -> np.ndarray:
        calls.append(len(X))
        return np.full(len(X), 7.0)  # exactly f_best: must be rejected (strict <)

    X = opt.ask(1, equal)
    assert sum(calls) == 500 and opt.last_tries == 500 and opt.last_accepted == 0
    assert X.shape == (100, 7)


def test_select_needs_an_objective():
    opt = _told("eda-select", 20.0)
    with pytest.raises(ValueError, match="needs an objective"):
        opt.ask(1)


def test_f_best_tracks_lowest_feasible_objective_over_generations():
    opt = EDA([0.0], [1.0], population=4)
    X = np.zeros((4, 1))
    opt.tell(0, X, [5, 6, 7, 8], [1.0, 2.0, 3.0, 0.5], [False, True, True, False])
    assert opt.f_best == 2.0
    opt.tell(1, X, [5, 6, 7, 8], [1.0, 4.0, 1.5, 0.5], [False, True, True, False])
    assert opt.f_best == 1.5
    opt.tell(2, X, [5, 6, 7, 8], [1.0, 4.0, 3.0, 0.5], [False, True, True, False])
    assert opt.f_best == 1.5


# ---------------------------------------------------------------------------- SBX
def _hand_sbx(a: float, b: float, lo: float, hi: float, eta: float, u: float):
    def bq(beta: float) -> float:
        alpha = 2.0 - beta ** (-(eta + 1.0))
        if u <= 1.0 / alpha:
            return (u * alpha) ** (1.0 / (eta + 1.0))
        return (1.0 / (2.0 - u * alpha)) ** (1.0 / (eta + 1.0))

    c1 = 0.5 * ((a + b) - bq(1.0 + 2.0 * (a - lo) / (b - a)) * (b - a))
    c2 = 0.5 * ((a + b) + bq(1.0 + 2.0 * (hi - b) / (b - a)) * (b - a))
    return c1, c2


def test_sbx_hand_computed_parents_1_and_3_in_0_5():
    # u = 0.3: beta = 2 (lower side), 3 (upper side); alpha = 2 - beta^-16; u <= 1/alpha, so
    # beta_q = (0.3 alpha)^(1/16) ~ 0.6^(1/16) = 0.96858; c1 = 2 - beta_q1, c2 = 2 + beta_q2
    c1, c2 = sbx_children(1.0, 3.0, 0.0, 5.0, 15.0, 0.3)
    h1, h2 = _hand_sbx(1.0, 3.0, 0.0, 5.0, 15.0, 0.3)
    assert float(c1) == pytest.approx(h1, rel=1e-14)
    assert float(c2) == pytest.approx(h2, rel=1e-14)
    assert float(c1) == pytest.approx(2.0 - 0.6 ** (1 / 16), abs=1e-5)
    assert float(c2) == pytest.approx(2.0 + 0.6 ** (1 / 16), abs=1e-6)
    # u = 0.8 takes the other branch: beta_q = (1 / (2 - 0.8 alpha))^(1/16) ~ 2.5^(1/16)
    c1, c2 = sbx_children(3.0, 1.0, 0.0, 5.0, 15.0, 0.8)  # parent order does not matter
    h1, h2 = _hand_sbx(1.0, 3.0, 0.0, 5.0, 15.0, 0.8)
    assert (float(c1), float(c2)) == pytest.approx((h1, h2), rel=1e-14)
    assert float(c1) == pytest.approx(2.0 - 2.5 ** (1 / 16), abs=1e-4)
    assert float(c1) < 1.0 and float(c2) > 3.0  # u > 0.5 expands


def test_sbx_unbounded_children_are_symmetric_about_the_parents_mean():
    u = np.array([0.01, 0.2, 0.5, 0.7, 0.99])
    c1, c2 = sbx_children(1.0, 3.0, -np.inf, np.inf, 15.0, u)
    np.testing.assert_allclose(c1 + c2, 4.0, rtol=0, atol=1e-12)
    # and equal the textbook unbounded SBX
    beta = np.where(u <= 0.5, (2 * u) ** (1 / 16), (1 / (2 * (1 - u))) ** (1 / 16))
    np.testing.assert_allclose(c1, 0.5 * ((1 + beta) * 1.0 + (1 - beta) * 3.0), rtol=1e-13)
    np.testing.assert_allclose(c2, 0.5 * ((1 - beta) * 1.0 + (1 + beta) * 3.0), rtol=1e-13)


def test_sbx_equal_parents_unchanged_and_results_within_bounds():
    c1, c2 = sbx_children(2.0, 2.0, 0.0, 5.0, 15.0, 0.9)
    assert float(c1) == 2.0 and float(c2) == 2.0
    rng = np.random.default_rng(7)
    m = 200_000
    lo = rng.uniform(-10, 10, m)
    hi = lo + rng.uniform(0, 5, m) * (rng.random(m) < 0.95)  # some lo == hi
    p1 = rng.uniform(lo, hi)
    p2 = rng.uniform(lo, hi)
    # a third of the parents sit exactly on a bound
    p1 = np.where(rng.random(m) < 0.33, lo, p1)
    p2 = np.where(rng.random(m) < 0.33, hi, p2)
    u = rng.random(m)
    u[:10] = 0.0
    u[10:20] = np.nextafter(1.0, 0.0)
    for eta in (0.0, 2.0, 15.0, 100.0):
        with np.errstate(divide="raise", invalid="raise"):  # underflow is fine
            c1, c2 = sbx_children(p1, p2, lo, hi, eta, u)
        assert np.all(np.isfinite(c1)) and np.all(np.isfinite(c2))
        assert np.all((lo <= c1) & (c1 <= hi) & (lo <= c2) & (c2 <= hi))
    P1, P2 = p1.reshape(-1, 4), p2.reshape(-1, 4)
    d1, d2 = sbx(P1, P2, lo.reshape(-1, 4), hi.reshape(-1, 4), 15.0, 0.9, 0.5, rng)
    assert np.all((lo.reshape(-1, 4) <= d1) & (d1 <= hi.reshape(-1, 4)))
    assert np.all((lo.reshape(-1, 4) <= d2) & (d2 <= hi.reshape(-1, 4)))


def test_sbx_probabilities():
    rng = np.random.default_rng(0)
    p1, p2 = np.zeros((20_000, 5)), np.ones((20_000, 5))
    lo, hi = -np.ones(5), 2 * np.ones(5)
    c1, c2 = sbx(p1, p2, lo, hi, 15.0, 0.9, 0.5, rng)
    changed = (c1 != p1) | (c2 != p2)
    # a variable changes iff the pair crosses (0.9) and the variable is picked (0.5): 0.45
    assert abs(changed.mean() - 0.45) < 0.01
    # the lower and upper children go to either offspring with probability 0.5 each
    assert abs(np.mean(c1[changed] > c2[changed]) - 0.5) < 0.01
    none = sbx(p1, p2, lo, hi, 15.0, 0.0, 0.5, rng)
    np.testing.assert_array_equal(none[0], p1)
    np.testing.assert_array_equal(none[1], p2)


# ---------------------------------------------------------------------------- polynomial mutation
def test_polynomial_mutation_hand_computed_both_branches():
    eta, p = 20.0, 1.0 / 21.0
    # x = 1 in [0, 5]: d1 = 0.2, d2 = 0.8
    u = 0.2  # u < 0.5: delta_q = (2u + (1 - 2u)(1 - d1)^21)^(1/21) - 1
    want = 1.0 + ((0.4 + 0.6 * 0.8**21) ** p - 1.0) * 5.0
    assert float(polynomial_mutation_values(1.0, 0.0, 5.0, eta, u)) == pytest.approx(want, 1e-14)
    assert want == pytest.approx(0.78966, abs=1e-4)
    u = 0.7  # u >= 0.5: delta_q = 1 - (2(1 - u) + 2(u - 0.5)(1 - d2)^21)^(1/21)
    want = 1.0 + (1.0 - (0.6 + 0.4 * 0.2**21) ** p) * 5.0
    assert float(polynomial_mutation_values(1.0, 0.0, 5.0, eta, u)) == pytest.approx(want, 1e-14)
    assert want > 1.0
    # u = 0.5 leaves x; u = 0 maps to the lower bound exactly; u -> 1 approaches the upper
    assert float(polynomial_mutation_values(1.0, 0.0, 5.0, eta, 0.5)) == 1.0
    assert float(polynomial_mutation_values(1.0, 0.0, 5.0, eta, 0.0)) == pytest.approx(0, abs=1e-12)
    top = float(polynomial_mutation_values(1.0, 0.0, 5.0, eta, np.nextafter(1.0, 0.0)))
    assert 4.99 < top <= 5.0


def test_polynomial_mutation_within_bounds_and_fixed_variables_stay():
    rng = np.random.default_rng(11)
    m = 200_000
    lo = rng.uniform(-10, 10, m)
    hi = lo + rng.uniform(0, 5, m) * (rng.random(m) < 0.95)
    x = rng.uniform(lo, hi)
    x = np.where(rng.random(m) < 0.2, lo, np.where(rng.random(m) < 0.2, hi, x))
    u = rng.random(m)
    with np.errstate(divide="raise", invalid="raise"):  # underflow is fine
        y = polynomial_mutation_values(x, lo, hi, 20.0, u)
    assert np.all((lo <= y) & (y <= hi))
    fixed = lo == hi
    assert fixed.any()
    np.testing.assert_array_equal(y[fixed], x[fixed])
    # per-variable mutation probability 0.1: interior points of [0, 1] always move when picked
    X = rng.uniform(0.25, 0.75, (40_000, 5))
    Y = polynomial_mutation(X, np.zeros(5), np.ones(5), 20.0, 0.1, rng)
    assert abs(np.mean(Y != X) - 0.1) < 0.005  # 0.005 is > 5 standard errors (0.0006)
    assert np.all((Y >= 0) & (Y <= 1))


# ---------------------------------------------------------------------------- GA
def test_ga_without_variation_copies_elite_parents_and_keeps_bounds():
    opt = GA(LO7, HI7, population=11, seed=1, crossover_prob=0.0, mutation_prob=0.0)
    X0 = opt.ask(0)
    tell_sphere(opt, 0, X0)
    X1 = opt.ask(1)
    assert X1.shape == (11, 7)  # odd population: the last pair's second child is dropped
    assert opt.elite is not None and len(opt.elite) == 6
    for row in X1:
        assert np.any(np.all(opt.elite == row, axis=1))
    ga = GA(LO7, HI7, population=50, seed=1)
    X = ga.ask(0)
    for g in range(5):
        tell_sphere(ga, g, X)
        X = ga.ask(g + 1)
        assert np.all(X >= LO7) and np.all(X <= HI7)


@pytest.mark.parametrize("name", ALL)
def test_fixed_variable_stays_fixed(name):
    lo = np.array([0.0, 2.5, -1.0])
    hi = np.array([1.0, 2.5, 1.0])
    opt = make(name, lo, hi, population=20, seed=4)
    for g in range(4):
        X = opt.ask(g, sphere)
        assert np.all(X[:, 1] == 2.5)
        tell_sphere(opt, g, X)


# ---------------------------------------------------------------------------- determinism
def _run(opt: Optimizer, gens: range) -> list[np.ndarray]:
    out = []
    for g in gens:
        X = opt.ask(g, sphere)
        out.append(X)
        tell_sphere(opt, g, X)
    return out


def test_generation_zero_identical_across_all_algorithms():
    pops = [make(name, LO7, HI7, population=100, seed=9).ask(0, sphere) for name in ALL]
    for X in pops[1:]:
        np.testing.assert_array_equal(X, pops[0])
    want = np.random.default_rng([9, 0]).random((100, 7)) * 10.0 - 5.0
    np.testing.assert_allclose(pops[0], want, rtol=0, atol=1e-15)
    assert np.all(pops[0] >= LO7) and np.all(pops[0] <= HI7)
    other = make("eda", LO7, HI7, population=100, seed=10).ask(0)
    assert not np.array_equal(other, pops[0])


@pytest.mark.parametrize("name", ALL)
def test_same_seed_same_run_other_seed_differs(name):
    a = _run(make(name, LO7, HI7, population=40, seed=5), range(5))
    b = _run(make(name, LO7, HI7, population=40, seed=5), range(5))
    c = _run(make(name, LO7, HI7, population=40, seed=6), range(5))
    for x, y, z in zip(a, b, c, strict=True):
        np.testing.assert_array_equal(x, y)
        assert not np.array_equal(x, z)


@pytest.mark.parametrize("name", ALL)
def test_resume_from_json_state_is_bit_identical(name):
    full = _run(make(name, LO7, HI7, population=40, seed=2), range(7))
    first = make(name, LO7, HI7, population=40, seed=2)
    _run(first, range(3))
    state = json.loads(json.dumps(first.state(), allow_nan=False))
    assert state["name"] == name and state["generation"] == 2
    resumed = Optimizer.from_state(state)
    assert type(resumed) is type(first) and resumed.name == name
    assert resumed.f_best == first.f_best
    rest = _run(resumed, range(3, 7))
    for x, y in zip(full[3:], rest, strict=True):
        np.testing.assert_array_equal(x, y)


def test_state_round_trip_before_any_feasible_and_class_checks():
    opt = GA(LO7, HI7, population=10, seed=1, eta_c=5.0)
    X = opt.ask(0)
    opt.tell(0, X, np.full(10, np.inf), np.full(10, np.nan), np.zeros(10, dtype=bool))
    state = json.loads(json.dumps(opt.state(), allow_nan=False))
    back = GA.from_state(state)
    assert back.f_best == math.inf and isinstance(back, GA) and back.eta_c == 5.0
    assert back.elite_fitness is not None and np.all(np.isinf(back.elite_fitness))
    np.testing.assert_array_equal(back.ask(1), opt.ask(1))
    with pytest.raises(ValueError, match="not 'eda'"):
        EDA.from_state(state)
    fresh = EDA.from_state(EDA(LO7, HI7).state())
    with pytest.raises(RuntimeError, match="before any tell"):
        fresh.ask(1)


# ---------------------------------------------------------------------------- convergence
def _sphere_best(name: str, seed: int) -> float:
    """Lowest sphere value among all designs of 30 generations (0..29), population 100."""
    opt = make(name, LO7, HI7, population=100, seed=seed)
    return float(min(sphere(X).min() for X in _run(opt, range(30))))


def test_sphere_convergence_eda_and_ga():
    # measured over seeds 0..19: EDA best 8.9e-7 .. 3.9e-6, GA best 0.013 .. 0.041
    eda = [_sphere_best("eda", s) for s in range(3)]
    ga = [_sphere_best("ga", s) for s in range(3)]
    assert max(eda) < 1e-4
    assert max(ga) < 0.1
    assert max(eda) < min(ga)


# ---------------------------------------------------------------------------- validation
def test_bound_and_parameter_validation():
    with pytest.raises(ValueError, match=r"lower\[2\] = 3.0 > upper\[2\] = 1.0"):
        EDA([0, 0, 3], [1, 1, 1])
    with pytest.raises(ValueError, match=r"upper\[1\] must be finite"):
        GA([0, 0], [1, np.inf])
    with pytest.raises(ValueError, match=r"lower\[0\] must be finite"):
        EDA([np.nan], [1])
    with pytest.raises(ValueError, match="lower has 2 variables but upper has 3"):
        EDA([0, 0], [1, 1, 1])
    with pytest.raises(ValueError, match="at least one variable"):
        EDA([], [])
    with pytest.raises(ValueError, match="population must be >= 2"):
        EDA([0], [1], population=1)
    with pytest.raises(ValueError, match="truncation must be in"):
        EDA([0], [1], truncation=0.0)
    with pytest.raises(ValueError, match="truncation must be in"):
        GA([0], [1], truncation=1.5)
    with pytest.raises(ValueError, match="mutation_prob must be in"):
        GA([0], [1], mutation_prob=-0.1)
    with pytest.raises(ValueError, match="unknown optimiser 'cma'"):
        make("cma", [0], [1])
    with pytest.raises(ValueError, match="select=False"):
        make("ga-select", [0], [1], select=False)
    with pytest.raises(ValueError, match="fitness has 2 values for 3 designs"):
        EDA([0], [1], population=3).tell(0, np.zeros((3, 1)), [1, 2], [1, 2, 3], [1, 1, 1])
    assert make("ga-select", [0], [1]).select and make("eda", [0], [1]).name == "eda"
