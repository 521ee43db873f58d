"""Repeated seeded runs of several algorithms, with the paper's statistics (Table I, Fig. 5).

Run r of every algorithm uses seed base_seed + r, so all algorithms of one run index start
from the same initial population, as in the paper. Whole runs are spread over a local
process pool (each run evaluates serially), and every finished run is saved, so a study
that is interrupted picks up where it stopped. Any registered algorithms can be compared,
the outside peers among them; each is tested against a reference (the default algorithm
when it is in the study, else the first listed) with Welch's t-test and the Mann-Whitney U
test, both two-sided. The study records its evaluator's fingerprint (fingerprint()), and
saved runs of another evaluator are never mixed in.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from core.optim import ALGORITHMS, DEFAULT_ALGORITHM, best_feasible_index
from core.problem import Problem, objective_kind
from core.reachability import DEFAULT_MODE
from core.run.report import plot_convergence
from core.run.runner import LocalEvaluator, Run, Settings, run_local

_PROBLEM: Problem | None = None


def _init(problem: Problem) -> None:
    global _PROBLEM
    _PROBLEM = problem


def compact(state: dict[str, Any]) -> dict[str, Any]:
    """What a study keeps of a run: settings, history, best design and wall time (a full run
    state also holds every evaluation, ~100x the size)."""
    if "evaluations" not in state:
        return state
    ev = state["evaluations"]
    i = best_feasible_index([e["objective"] for e in ev], [e["feasible"] for e in ev])
    best = None if i is None else ev[i]
    return {k: state[k] for k in ("settings", "history", "wall_seconds")} | {"best": best}


def fingerprint(problem: Problem, mode: str) -> str:
    """A 16-hex-digit fingerprint of what the evaluator computes for this problem: a hash of
    the problem's name, objective, alpha, sigma, bounds and target count, the mode, and the
    exact results of evaluating four probe designs (the default design, both bounds and their
    middle): objective, reachability, feasibility, and each target's certificate (rounded
    to 1e-9, so that a last-bit difference between machines does not count). It does not
    depend on git: any change to the problem or to the evaluator's results (a new sampling, a
    changed kernel, other IK seeds) changes it; a change of speed alone does not. The
    certificates count as well as the fractions: an evaluator that starts IK elsewhere
    reaches the probes' targets with other configurations, and other designs differently."""
    lo, hi = problem.robot.bounds
    probes = [problem.default_design, lo, hi, (np.asarray(lo) + np.asarray(hi)) / 2]
    results = []
    for x in probes:
        e = problem.evaluate(np.asarray(x, dtype=float), mode=mode)
        certs = hashlib.sha256()
        if e.detail is not None:
            for a in (e.detail.kappa, e.detail.theta):
                certs.update(np.nan_to_num(np.round(a, 9), nan=-1.0).tobytes())
        results.append(
            [
                repr(float(e.objective)),
                repr(float(e.reachability)),
                bool(e.feasible),
                certs.hexdigest()[:16],
            ]
        )
    data = {
        "problem": problem.name,
        "objective": problem.objective,
        "alpha": problem.alpha,
        "sigma": problem.sigma,
        "lower": [float(v) for v in lo],
        "upper": [float(v) for v in hi],
        "targets": int(problem.workspace.n_targets),
        "mode": mode,
        "probes": results,
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def _one_run(settings: Settings) -> dict[str, Any]:
    assert _PROBLEM is not None
    with LocalEvaluator(_PROBLEM, settings.mode, workers=1) as ev:
        run = run_local(Run(_PROBLEM, settings), ev)
    return compact(run.to_state())


def final_objective(run: dict[str, Any]) -> float:
    return math.nan if run["best"] is None else float(run["best"]["objective"])


def reference(algorithms: list[str]) -> str:
    """The algorithm the others are tested against: the default if present, else the first."""
    return DEFAULT_ALGORITHM if DEFAULT_ALGORITHM in algorithms else algorithms[0]


def summarise(problem: Problem, runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Mean / SD of the final best feasible objective per algorithm, and each algorithm's
    two-sided Welch t-test and Mann-Whitney U p-values against the reference (over the
    runs that found a feasible design)."""
    table = {}
    finals = {}
    ref = reference(list(runs))
    for alg, rs in runs.items():
        f = np.array([final_objective(r) for r in rs])
        finals[alg] = f[np.isfinite(f)]
        table[alg] = {
            "peer": ALGORITHMS[alg].peer,
            "runs": len(rs),
            "feasible_runs": int(np.isfinite(f).sum()),
            "mean": float(np.mean(finals[alg])) if finals[alg].size else None,
            "sd": float(np.std(finals[alg], ddof=1)) if finals[alg].size > 1 else None,
            "min": float(np.min(finals[alg])) if finals[alg].size else None,
            "wall_seconds_per_run": float(np.mean([r["wall_seconds"] for r in rs])),
            "final": [None if not math.isfinite(v) else v for v in f.tolist()],
        }
    pairs = []
    for alg in runs:
        if alg == ref:
            continue
        fa, fb = finals[ref], finals[alg]
        row: dict[str, Any] = {"a": ref, "b": alg, "welch_p": None, "mann_whitney_p": None}
        if fa.size > 1 and fb.size > 1:
            row["welch_p"] = float(stats.ttest_ind(fa, fb, equal_var=False).pvalue)
            row["mann_whitney_p"] = float(
                stats.mannwhitneyu(fa, fb, alternative="two-sided").pvalue
            )
        pairs.append(row)
    return {
        "problem": problem.name,
        "unit": objective_kind(problem.objective).unit,
        "table": table,
        "reference": ref,
        "pairs": pairs,
    }


def _fmt(v: float | None, digits: int = 2) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _fmt_p(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.2g}"


def markdown(summary: dict[str, Any], settings: dict[str, Any]) -> str:
    unit = summary["unit"]
    ref = summary["reference"]
    last_seed = settings["seed"] + settings["runs"] - 1
    p = {row["b"]: row for row in summary["pairs"]}
    lines = [
        f"### {summary['problem']}",
        "",
        f"population {settings['population']}, {settings['generations']} generations, "
        f"mode {settings['mode']}, seeds {settings['seed']}..{last_seed}, "
        f"evaluator fingerprint {settings.get('fingerprint', 'n/a')}",
        "",
        f"| algorithm | runs (feasible) | mean ({unit}) | SD | best | Welch p vs {ref} | "
        f"Mann-Whitney p vs {ref} | wall s / run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for alg, t in summary["table"].items():
        label = f"{alg} (peer)" if t.get("peer") else alg
        welch = "-" if alg == ref else _fmt_p(p[alg]["welch_p"])
        mw = "-" if alg == ref else _fmt_p(p[alg]["mann_whitney_p"])
        lines.append(
            f"| {label} | {t['runs']} ({t['feasible_runs']}) | {_fmt(t['mean'])} | "
            f"{_fmt(t['sd'])} | {_fmt(t['min'])} | {welch} | {mw} | "
            f"{_fmt(t['wall_seconds_per_run'], 1)} |"
        )
    lines += [
        "",
        "p-values: two-sided, over the runs with a feasible design; (peer): an "
        "outside library's algorithm with its defaults.",
    ]
    return "\n".join(lines) + "\n"


def study(
    problem: Problem,
    algorithms: list[str],
    runs: int,
    out: Path,
    *,
    population: int,
    generations: int,
    mode: str = DEFAULT_MODE,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or finish) the study into out: runs/*.json, study.json, study.md, study.png."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    pop, gens = population, generations
    jobs = {
        (alg, r): Settings(
            algorithm=alg, population=pop, generations=gens, seed=seed + r, mode=mode
        )
        for alg in algorithms
        for r in range(runs)
    }
    fp = fingerprint(problem, mode)
    states: dict[tuple[str, int], dict[str, Any]] = {}
    for key in jobs:
        f = out / "runs" / f"{key[0]}-{key[1]:02d}.json"
        if f.exists():
            st = compact(json.loads(f.read_text()))
            # a saved run counts only for the same settings and the same evaluator
            if st["settings"] == vars(jobs[key]) and st.get("fingerprint") == fp:
                states[key] = st
    todo = [k for k in jobs if k not in states]
    say = progress or (lambda s: print(s, file=sys.stderr, flush=True))
    say(f"{problem.name}: {len(states)} runs saved, {len(todo)} to go")
    n_workers = max(1, min(workers or mp.cpu_count(), len(todo) or 1))
    if todo:
        with ProcessPoolExecutor(
            n_workers,
            mp_context=mp.get_context("fork"),
            initializer=_init,
            initargs=(problem,),
        ) as pool:
            futs = {pool.submit(_one_run, jobs[k]): k for k in todo}
            for i, fut in enumerate(as_completed(futs), 1):
                k = futs[fut]
                st = fut.result() | {"fingerprint": fp}
                (out / "runs" / f"{k[0]}-{k[1]:02d}.json").write_text(json.dumps(st))
                states[k] = st
                say(
                    f"  [{i}/{len(todo)}] {k[0]} run {k[1]}: final {_fmt(final_objective(st))}"
                    f" in {st['wall_seconds']:.1f} s"
                )
    by_alg = {alg: [states[(alg, r)] for r in range(runs)] for alg in algorithms}
    summary = summarise(problem, by_alg)
    settings = {
        "population": pop,
        "generations": gens,
        "mode": mode,
        "seed": seed,
        "runs": runs,
        "workers": n_workers,
        "fingerprint": fp,
    }
    summary["settings"] = settings
    (out / "study.json").write_text(json.dumps(summary, indent=1))
    (out / "study.md").write_text(markdown(summary, settings))
    plot_convergence(
        {a: [rs["history"] for rs in v] for a, v in by_alg.items()},
        objective_kind(problem.objective).unit,
        out / "study.png",
        f"{problem.name}: mean best feasible over {runs} runs",
    )
    return summary
