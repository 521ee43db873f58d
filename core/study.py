"""Repeated seeded runs of several algorithms, with the paper's statistics (Table I, Fig. 5).

Run r of every algorithm uses seed base_seed + r, so all algorithms of one run index start
from the same initial population, as in the paper. Whole runs are spread over a local
process pool (each run evaluates serially), and every finished run is saved, so a study
that is interrupted picks up where it stopped.
"""

from __future__ import annotations

import itertools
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

from core.objectives import objective_kind
from core.problem import Problem
from core.report import plot_convergence
from core.runner import LocalEvaluator, Run, Settings, run_local

_PROBLEM: Problem | None = None


def _init(problem: Problem) -> None:
    global _PROBLEM
    _PROBLEM = problem


def compact(state: dict[str, Any]) -> dict[str, Any]:
    """What a study keeps of a run: settings, history, best design and wall time (a full run
    state also holds every evaluation, ~100x the size)."""
    if "evaluations" not in state:
        return state
    best = None
    for e in state["evaluations"]:
        if e["feasible"] and (best is None or e["objective"] < best["objective"]):
            best = e
    return {k: state[k] for k in ("settings", "history", "wall_seconds")} | {"best": best}


def _one_run(settings: Settings) -> dict[str, Any]:
    assert _PROBLEM is not None
    with LocalEvaluator(_PROBLEM, settings.mode, workers=1) as ev:
        run = run_local(Run(_PROBLEM, settings), ev)
    return compact(run.to_state())


def final_objective(run: dict[str, Any]) -> float:
    return math.nan if run["best"] is None else float(run["best"]["objective"])


def summarise(problem: Problem, runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Mean / SD of the final best feasible objective per algorithm and pairwise p-values."""
    table = {}
    finals = {}
    for alg, rs in runs.items():
        f = np.array([final_objective(r) for r in rs])
        finals[alg] = f[np.isfinite(f)]
        table[alg] = {
            "runs": len(rs),
            "feasible_runs": int(np.isfinite(f).sum()),
            "mean": float(np.mean(finals[alg])) if finals[alg].size else None,
            "sd": float(np.std(finals[alg], ddof=1)) if finals[alg].size > 1 else None,
            "min": float(np.min(finals[alg])) if finals[alg].size else None,
            "wall_seconds_per_run": float(np.mean([r["wall_seconds"] for r in rs])),
            "final": [None if not math.isfinite(v) else v for v in f.tolist()],
        }
    pairs = []
    for a, b in itertools.combinations(runs, 2):
        fa, fb = finals[a], finals[b]
        row: dict[str, Any] = {"a": a, "b": b, "welch_p": None, "mann_whitney_p": None}
        if fa.size > 1 and fb.size > 1:
            row["welch_p"] = float(stats.ttest_ind(fa, fb, equal_var=False).pvalue)
            row["mann_whitney_p"] = float(
                stats.mannwhitneyu(fa, fb, alternative="two-sided").pvalue
            )
        pairs.append(row)
    return {"problem": problem.name, "unit": objective_kind(problem.objective).unit, "table": table,
            "pairs": pairs}  # fmt: skip


def _fmt(v: float | None, digits: int = 2) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _fmt_p(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.2g}"


def markdown(summary: dict[str, Any], settings: dict[str, Any]) -> str:
    unit = summary["unit"]
    last_seed = settings["seed"] + settings["runs"] - 1
    lines = [
        f"### {summary['problem']}",
        "",
        f"population {settings['population']}, {settings['generations']} generations, "
        f"mode {settings['mode']}, seeds {settings['seed']}..{last_seed}",
        "",
        f"| algorithm | runs (feasible) | mean ({unit}) | SD | best | wall s / run |",
        "|---|---|---|---|---|---|",
    ]
    for alg, t in summary["table"].items():
        lines.append(
            f"| {alg} | {t['runs']} ({t['feasible_runs']}) | {_fmt(t['mean'])} | "
            f"{_fmt(t['sd'])} | {_fmt(t['min'])} | {_fmt(t['wall_seconds_per_run'], 1)} |"
        )
    lines += ["", "| pair | Welch t-test p | Mann-Whitney U p |", "|---|---|---|"]
    for p in summary["pairs"]:
        lines.append(
            f"| {p['a']} vs {p['b']} | {_fmt_p(p['welch_p'])} | {_fmt_p(p['mann_whitney_p'])} |"
        )
    return "\n".join(lines) + "\n"


def study(
    problem: Problem,
    algorithms: list[str],
    runs: int,
    out: Path,
    *,
    population: int,
    generations: int,
    mode: str = "fast",
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or finish) the study into out: runs/*.json, study.json, study.md, study.png."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    pop, gens = population, generations
    jobs = {
        (alg, r): Settings(algorithm=alg, population=pop, generations=gens, seed=seed + r,
                           mode=mode)
        for alg in algorithms
        for r in range(runs)
    }  # fmt: skip
    states: dict[tuple[str, int], dict[str, Any]] = {}
    for key in jobs:
        f = out / "runs" / f"{key[0]}-{key[1]:02d}.json"
        if f.exists():
            st = compact(json.loads(f.read_text()))
            if st["settings"] == vars(jobs[key]):
                states[key] = st
    todo = [k for k in jobs if k not in states]
    say = progress or (lambda s: print(s, file=sys.stderr, flush=True))
    say(f"{problem.name}: {len(states)} runs saved, {len(todo)} to go")
    n_workers = max(1, min(workers or mp.cpu_count(), len(todo) or 1))
    if todo:
        with ProcessPoolExecutor(
            n_workers, mp_context=mp.get_context("fork"), initializer=_init,
            initargs=(problem,),
        ) as pool:  # fmt: skip
            futs = {pool.submit(_one_run, jobs[k]): k for k in todo}
            for i, fut in enumerate(as_completed(futs), 1):
                k = futs[fut]
                st = fut.result()
                (out / "runs" / f"{k[0]}-{k[1]:02d}.json").write_text(json.dumps(st))
                states[k] = st
                say(f"  [{i}/{len(todo)}] {k[0]} run {k[1]}: final {_fmt(final_objective(st))}"
                    f" in {st['wall_seconds']:.1f} s")  # fmt: skip
    by_alg = {alg: [states[(alg, r)] for r in range(runs)] for alg in algorithms}
    summary = summarise(problem, by_alg)
    settings = {"population": pop, "generations": gens, "mode": mode, "seed": seed,
                "runs": runs, "workers": n_workers}  # fmt: skip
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
