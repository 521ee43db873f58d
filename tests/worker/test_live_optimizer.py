"""The Run a worker process keeps between a job's generations: the generation it records
next takes over its optimiser instead of replaying the run from the seed, and its
evaluations instead of reading them all back; a process that has not kept it (another one
recorded the generation before, or it restarted) catches up or rebuilds it. Either way the
job ends exactly where the in-process run ends."""

import random

import pytest
from engine_loop import QueueDispatch, deliver

from core.optim.library import FeasibleCMA
from core.problem.builtins import builtin
from core.run import LocalEvaluator, Run, run_local
from core.spec import ProblemSpec
from worker import engine
from worker.jobs import job_settings

SPEC = {
    "problem": ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True),
    "algorithm": "cma-screen",
    "population": 8,
    "generations": 4,
    "seed": 4,
    "mode": "fast",
}


@pytest.fixture(scope="module")
def in_process():
    p = builtin("mobile_platform")
    with LocalEvaluator(p, "fast", workers=1) as ev:
        return run_local(Run(p, job_settings(SPEC)), ev)


@pytest.fixture()
def starts(monkeypatch):
    """The generations told each time a CMA-ES library object is built (from the seed)."""
    calls = []
    start = FeasibleCMA._start

    def counted(self, U0, told):
        calls.append(len(self._told))
        return start(self, U0, told)

    monkeypatch.setattr(FeasibleCMA, "_start", counted)
    return calls


def run_job(store, monkeypatch, process_of):
    """Run the job, each delivery in the worker process process_of(rng) picks (a key of its
    kept optimisers; a new key is a process that has just started)."""
    processes: dict[str, dict] = {}
    jid, _ = store.create_job("alice", SPEC, total=8 * 4)
    d = QueueDispatch()
    d.start(jid)
    rng = random.Random(0)
    while d.queue:
        rng.shuffle(d.queue)
        monkeypatch.setattr(engine, "_RUNS", processes.setdefault(process_of(rng), {}))
        deliver(store, d, d.queue.pop())
    return jid, processes


def assert_as_in_process(store, jid, ref):
    job, result = store.job(jid), store.result(jid)
    assert job["state"] == "succeeded" and result["evaluations_done"] == 32
    strip = lambda hs: [{k: v for k, v in h.items() if k != "eval_seconds"} for h in hs]  # noqa: E731
    assert strip(result["history"]) == strip(ref.to_state()["history"])
    assert result["best"]["x"] == ref.best_so_far().x


def test_one_process_records_every_generation_on_its_live_optimiser(
    store, monkeypatch, in_process, starts
):
    read = []  # the first generation whose evaluations each record reads back
    load_run = store.load_run

    def reading(jid, since=0):
        read.append(since)
        return load_run(jid, since=since)

    monkeypatch.setattr(store, "load_run", reading)
    jid, processes = run_job(store, monkeypatch, lambda rng: "w1")
    assert_as_in_process(store, jid, in_process)
    assert starts == [0]  # built by generation 0's tell, then taken over 3 times
    assert read == [0, 1, 2, 3]  # none: it kept those of the generations it recorded
    assert processes == {"w1": {}}  # and let go when the job ended


def test_a_process_restarted_before_each_generation_rebuilds_it_with_the_same_result(
    store, monkeypatch, in_process, starts
):
    fresh = iter(range(10**6))
    jid, _ = run_job(store, monkeypatch, lambda rng: f"w{next(fresh)}")
    assert_as_in_process(store, jid, in_process)
    # built by generation 0's tell; each later generation replays the run from the seed
    assert starts == [0, 1, 2, 3]  # (the generations told when it is built)


def test_two_processes_take_over_what_their_own_optimiser_lacks(
    store, monkeypatch, in_process, starts
):
    jid, _ = run_job(store, monkeypatch, lambda rng: rng.choice(["w1", "w2"]))
    assert_as_in_process(store, jid, in_process)
    # at most once from the seed per process: after that each catches up from its own
    assert starts[0] == 0 and len(starts) <= 2


def test_a_kept_run_ahead_of_the_store_is_not_used(store, monkeypatch, in_process):
    """Redis came back without its last writes: the store's run is behind the kept one."""
    jid, _ = store.create_job("alice", SPEC, total=8 * 4)
    d = QueueDispatch()
    d.start(jid)
    monkeypatch.setattr(engine, "_RUNS", {})
    while store.job(jid).get("generation") != 1:
        deliver(store, d, d.queue.pop(0))
    lib = in_process.optimizer._lib
    engine._RUNS[jid] = in_process  # 4 generations recorded; the store has 1
    _, _, run = engine._load(store, jid)
    full = Run.from_state(builtin("mobile_platform"), store.load_run(jid))
    assert run.generation == 1 and run.evaluations == full.evaluations
    assert run.optimizer.state() == full.optimizer.state()
    assert in_process.optimizer._lib is lib  # not taken over
