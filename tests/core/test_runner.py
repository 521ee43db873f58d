"""The generation loop: serial == pool, resume == straight-through, a real short run."""

import json

import numpy as np
import pytest

from core.optim import ALGORITHMS, DEFAULT_ALGORITHM
from core.problem.builtins import builtin
from core.run import LocalEvaluator, Run, Settings, run_local
from core.spec import ProblemSpec


def strip_times(state):
    """Run state without wall-clock fields (everything else must match bit for bit)."""
    s = json.loads(json.dumps(state))
    s.pop("wall_seconds")
    for h in s["history"]:
        h.pop("eval_seconds")
    for e in s["evaluations"]:
        e.pop("seconds")
    return s


@pytest.fixture(scope="module")
def problem():
    return builtin("mobile_platform")


PEERS = [a for a in ALGORITHMS if ALGORITHMS[a].peer]


def small(algorithm="eda", generations=3, seed=2, population=16):
    return Settings(algorithm=algorithm, population=population, generations=generations,
                    seed=seed)  # fmt: skip


@pytest.mark.parametrize("algorithm", ["eda", "ga-select", DEFAULT_ALGORITHM, "pymoo-ga"])
def test_pool_equals_serial(problem, algorithm):
    runs = []
    for workers in (1, 2):
        with LocalEvaluator(problem, "fast", workers) as ev:
            runs.append(run_local(Run(problem, small(algorithm)), ev))
    assert strip_times(runs[0].to_state()) == strip_times(runs[1].to_state())
    assert len(runs[0].evaluations) == 3 * 16


RESUMED = dict.fromkeys(["eda", DEFAULT_ALGORITHM, "cma-feasible", "cma-screen", *PEERS])


@pytest.mark.parametrize("algorithm", RESUMED)
def test_resume_equals_straight_through(problem, algorithm):
    settings = {"algorithm": algorithm, "population": 8}
    with LocalEvaluator(problem, "fast", 1) as ev:
        straight = run_local(Run(problem, small(generations=4, **settings)), ev)
        part = run_local(Run(problem, small(generations=2, **settings)), ev)
        state = json.loads(json.dumps(part.to_state()))  # through JSON, as on disk
        resumed = Run.from_state(problem, state)
        resumed.settings.generations = 4
        run_local(resumed, ev)
    assert strip_times(resumed.to_state()) == strip_times(straight.to_state())
    # generation 0 is the shared uniform population whatever the algorithm
    x0 = [e.x for e in straight.evaluations if e.generation == 0]
    want = Run(problem, small(generations=4, algorithm="eda", population=8)).ask()
    np.testing.assert_array_equal(np.array(x0), want)


def test_history_tracks_best_feasible_and_quantiles(problem):
    with LocalEvaluator(problem, "fast", 1) as ev:
        run = run_local(Run(problem, small(generations=2)), ev)
    for h in run.history:
        evs = [e for e in run.evaluations if e.generation <= h.generation and e.feasible]
        if evs:
            assert h.best_objective == min(e.objective for e in evs)
        fit = [e.fitness for e in run.evaluations if e.generation == h.generation]
        assert h.fitness_min == min(fit) and h.fitness_max == max(fit)
        assert h.fitness_median == pytest.approx(np.median(fit))
    best = run.best_so_far()
    assert best is not None and best.feasible
    # the best design is feasible with the recorded objective when evaluated again
    ev = problem.evaluate(np.array(best.x), mode="fast")
    assert ev.feasible and ev.objective == best.objective


def test_short_mobile_platform_run_ends_with_a_feasible_design(problem):
    with LocalEvaluator(problem, "fast", 2) as ev:
        run = run_local(Run(problem, Settings("eda", population=30, generations=6, seed=0)), ev)
    best = run.best_so_far()
    assert best is not None and best.reachability >= 0.95
    assert best.objective < np.sum(problem.robot.upper)
    objs = [h.best_objective for h in run.history if h.best_objective is not None]
    assert objs == sorted(objs, reverse=True)  # best-so-far never gets worse


def test_bad_settings_and_select_with_torque():
    with pytest.raises(ValueError, match=f"algorithm must be one of {', '.join(ALGORITHMS)}$"):
        Settings(algorithm="cmaes")
    with pytest.raises(ValueError, match="population must be at least 2"):
        Settings(population=1)
    with pytest.raises(ValueError, match="mode must be one of fast, paper, reference"):
        Settings(mode="quick")
    with pytest.raises(ValueError, match="select generation needs a cheap objective"):
        Run(builtin("spot_welding"), Settings(algorithm="eda-select"))
    run = Run(builtin("mobile_platform"), Settings(generations=1, population=4))
    with LocalEvaluator(run.problem, "fast", 1) as ev:
        run_local(run, ev)
    with pytest.raises(ValueError, match="finished all its generations"):
        run.ask()


def test_settings_for_problem_given_then_suggested_then_defaults():
    spot = ProblemSpec.builtin("spot_welding")
    s = Settings.for_problem(spot)
    assert (s.algorithm, s.population, s.generations, s.seed, s.mode) == (
        DEFAULT_ALGORITHM, 100, 30, 0, "fast",
    )  # fmt: skip
    s = Settings.for_problem(spot, algorithm="ga", population=8, generations=2, seed=5,
                             mode="paper")  # fmt: skip
    assert (s.algorithm, s.population, s.generations, s.seed, s.mode) == ("ga", 8, 2, 5, "paper")
    custom = ProblemSpec.model_validate(
        {"workspace": {"points": [[0, 0, 10]]}, "population": 12, "generations": 7,
         "robot": {"joints": [{"spine": [1, 9], "r_min": 3}]}}
    )  # fmt: skip
    s = Settings.for_problem(custom)
    assert (s.population, s.generations) == (12, 7)
    with pytest.raises(ValueError, match="use it with total_length only"):
        Settings.for_problem(spot, algorithm="ga-select")
    with pytest.raises(ValueError, match="mode must be one of"):
        Settings.for_problem(spot, mode="slow")


def test_warm_up_evaluates_both_objectives(monkeypatch):
    """warm_up really evaluates a design of each objective (watched on Problem.evaluate,
    which still runs), each reaching its targets."""
    from core.problem import OBJECTIVES, Problem
    from core.run import warm_up

    seen: list[tuple[str, float, float]] = []
    evaluate = Problem.evaluate

    def watched(self, x, mode="paper"):
        ev = evaluate(self, x, mode)
        seen.append((self.objective, ev.objective, ev.reachability))
        return ev

    monkeypatch.setattr(Problem, "evaluate", watched)
    took = warm_up()
    assert sorted({o for o, _, _ in seen}) == sorted(OBJECTIVES)
    assert all(np.isfinite(f) and f > 0 and reach > 0 for _, f, reach in seen), seen
    assert took > 0.0


def test_records_say_which_evaluations_were_estimated(problem):
    """A run's records carry each evaluation's estimated flag, as Problem.evaluate gives it,
    through the saved state; an old state without the field reads as exact."""
    with LocalEvaluator(problem, "fast", 1) as ev:
        run = run_local(Run(problem, small(algorithm="eda", generations=1, seed=5)), ev)
    flags = [e.estimated for e in run.evaluations]
    assert any(flags) and not all(flags)  # random designs: some far below alpha, some not
    for e in run.evaluations[:6]:
        assert e.estimated == problem.evaluate(np.asarray(e.x), mode="fast").estimated
    state = json.loads(json.dumps(run.to_state()))
    assert [e["estimated"] for e in state["evaluations"]] == flags
    assert [e.estimated for e in Run.from_state(problem, state).evaluations] == flags
    for e in state["evaluations"]:
        del e["estimated"]
    assert not any(e.estimated for e in Run.from_state(problem, state).evaluations)


def test_run_keeps_its_optimiser_and_states_stay_as_recorded(problem, monkeypatch):
    """A live run asks and tells one optimiser object: rebuilding a library optimiser from
    its state replays every told generation, so a rebuild per generation would cost time
    quadratic in the generations. Each recorded state stays what it was when recorded."""
    from core.optim.base import Optimizer

    rebuilt = []
    real = Optimizer.from_state.__func__

    def counted(cls, state, **kw):
        rebuilt.append(1)
        return real(cls, state, **kw)

    monkeypatch.setattr(Optimizer, "from_state", classmethod(counted))
    run = Run(problem, small(algorithm="cma-screen", generations=4, population=8))
    states = []
    with LocalEvaluator(problem, "fast", 1) as ev:
        while not run.done:
            run.record(run.ask(), ev.map(run.generation, run.ask()), 0.0)
            states.append((run.optimizer_state, json.dumps(run.optimizer_state)))
    assert rebuilt == []
    for state, text in states:
        assert json.dumps(state) == text
    assert [len(s["extra"]["told"]) for s, _ in states] == [1, 2, 3, 4]
    # a run resumed from a state rebuilds once, then keeps that object
    resumed = Run.from_state(problem, json.loads(json.dumps(run.to_state())))
    resumed.settings.generations = 6
    with LocalEvaluator(problem, "fast", 1) as ev:
        run_local(resumed, ev)
    assert rebuilt == [1]
