"""Repeated seeded front searches of several front algorithms, scored by hypervolume.

Run r of every algorithm uses seed base_seed + r. Runs go one after another in this process
(each evaluates serially, so its run time is one core's), and every finished run is saved
(runs/ALGORITHM-RR.json: its front's objective values and run time), so an interrupted study
picks up where it stopped; saved runs of other settings or another evaluator (the
fingerprint of core.run.study) are run again.

Each run's front holds only feasible designs (exact, certified counts; core.run.front). All
fronts are scored against one reference point per study: over the union of every run's
front (all objectives minimised, reach negated), the worst value of each objective plus 5 %
of its range, so every front point counts and no run's points are clipped. The reference
point is recorded in study.json; a study with more runs or algorithms has its own. Each
algorithm's hypervolumes are tested against the reference algorithm (``nsga2``, pymoo's
defaults, when it is in the study, else the first listed) with Welch's t-test and the
Mann-Whitney U test, both two-sided, and the one-sided Mann-Whitney U test that it is the
greater.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from core.problem import Problem
from core.run.front import (
    FRONT_OBJECTIVES,
    REFERENCE_FRONT_ALGORITHM,
    front_algorithm,
    hypervolume,
    run_front,
)
from core.run.report import pyplot
from core.run.study import fingerprint

REFERENCE_MARGIN = 0.05  # of each objective's range over all fronts, beyond its worst value


def front_values(
    problem: Problem,
    objectives: list[str],
    *,
    algorithm: str,
    population: int,
    generations: int,
    seed: int,
    mode: str,
) -> dict[str, Any]:
    """One seeded front search (serial): its front's minimised objective values, size,
    evaluation count and run time."""
    t0 = time.perf_counter()
    r = run_front(
        problem,
        objectives,
        population=population,
        generations=generations,
        seed=seed,
        mode=mode,
        workers=1,
        algorithm=algorithm,
    )
    sense = np.array([FRONT_OBJECTIVES[n][1] for n in objectives])
    F = np.array([[r.values[i][n] for n in objectives] for i in r.front]).reshape(-1, len(sense))
    return {
        "front_minimised": (F * sense).tolist(),
        "front_size": len(r.front),
        "evaluations": len(r.records),
        "wall_seconds": time.perf_counter() - t0,
    }


def reference_point(fronts: list[np.ndarray], m: int) -> np.ndarray:
    """The worst value of each objective over all fronts plus REFERENCE_MARGIN of its range
    (a tiny margin when the range is zero)."""
    F = [f for f in fronts if len(f)]
    if not F:
        return np.ones(m)
    allF = np.vstack(F)
    lo, hi = allF.min(axis=0), allF.max(axis=0)
    return hi + np.maximum(REFERENCE_MARGIN * (hi - lo), 1e-9 * np.maximum(1.0, np.abs(hi)))


def reference_algorithm(algorithms: list[str]) -> str:
    return REFERENCE_FRONT_ALGORITHM if REFERENCE_FRONT_ALGORITHM in algorithms else algorithms[0]


def summarise(runs: dict[str, list[dict[str, Any]]], m: int) -> dict[str, Any]:
    """The reference point, each algorithm's hypervolumes (mean, SD, median), mean front size
    and run time, and its p-values against the reference algorithm."""
    fronts = {
        a: [np.asarray(r["front_minimised"], float).reshape(-1, m) for r in rs]
        for a, rs in runs.items()
    }
    ref_point = reference_point([f for fs in fronts.values() for f in fs], m)
    ref = reference_algorithm(list(runs))
    hv = {a: np.array([hypervolume(f, ref_point) for f in fs]) for a, fs in fronts.items()}
    table = {}
    for a, rs in runs.items():
        h = hv[a]
        row: dict[str, Any] = {
            "runs": len(rs),
            "hypervolume": h.tolist(),
            "mean": float(np.mean(h)),
            "sd": float(np.std(h, ddof=1)) if len(h) > 1 else None,
            "median": float(np.median(h)),
            "front_size_mean": float(np.mean([r["front_size"] for r in rs])),
            "wall_seconds_per_run": float(np.mean([r["wall_seconds"] for r in rs])),
            "welch_p": None,
            "mann_whitney_p": None,
            "mann_whitney_greater_p": None,
        }
        if a != ref and len(h) > 1 and len(hv[ref]) > 1:
            # a constant pair (identical hypervolumes) has no t statistic: nan, shown n/a
            with np.errstate(all="ignore"):
                row["welch_p"] = float(stats.ttest_ind(h, hv[ref], equal_var=False).pvalue)
            row["mann_whitney_p"] = float(
                stats.mannwhitneyu(h, hv[ref], alternative="two-sided").pvalue
            )
            row["mann_whitney_greater_p"] = float(
                stats.mannwhitneyu(h, hv[ref], alternative="greater").pvalue
            )
        table[a] = row
    return {"reference": ref, "reference_point": ref_point.tolist(), "table": table}


def _fmt(v: float | None, digits: int = 2) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _fmt_p(v: float | None) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.2g}"


def markdown(summary: dict[str, Any]) -> str:
    s = summary["settings"]
    ref = summary["reference"]
    point = ", ".join(f"{v:.6g}" for v in summary["reference_point"])
    lines = [
        f"### {summary['problem']}: {', '.join(summary['objectives'])}",
        "",
        f"population {s['population']}, {s['generations']} generations, mode {s['mode']}, "
        f"alpha {s['alpha']:g} %, seeds {s['seed']}..{s['seed'] + s['runs'] - 1}, evaluator "
        f"fingerprint {s['fingerprint']}; reference point ({point}) in "
        f"({', '.join(summary['objectives'])}), all minimised (reach negated)",
        "",
        f"| algorithm | runs | hypervolume mean +- SD | median | Mann-Whitney p vs {ref} "
        f"(two-sided / greater) | Welch p vs {ref} | mean front size | s / run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for a, t in summary["table"].items():
        mw = (
            "-"
            if a == ref
            else f"{_fmt_p(t['mann_whitney_p'])} / {_fmt_p(t['mann_whitney_greater_p'])}"
        )
        welch = "-" if a == ref else _fmt_p(t["welch_p"])
        lines.append(
            f"| {a} | {t['runs']} | {_fmt(t['mean'])} +- {_fmt(t['sd'])} | {_fmt(t['median'])} "
            f"| {mw} | {welch} | {_fmt(t['front_size_mean'], 1)} "
            f"| {_fmt(t['wall_seconds_per_run'], 1)} |"
        )
    lines += [
        "",
        "Hypervolume of each run's front (feasible, certified designs) against the "
        "reference point: the union of all fronts' worst values plus 5 % of their range; "
        "run time: one run, evaluating serially on one core.",
    ]
    return "\n".join(lines) + "\n"


def plot_box(summary: dict[str, Any], path: Path) -> None:
    plt = pyplot()
    names = list(summary["table"])
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    ax.boxplot([summary["table"][a]["hypervolume"] for a in names])
    ax.set_xticks(range(1, len(names) + 1), names)
    ax.set_ylabel("hypervolume")
    s = summary["settings"]
    ax.set_title(
        f"{summary['problem']} ({', '.join(summary['objectives'])}): {s['runs']} seeds, "
        f"population {s['population']}, {s['generations']} generations",
        fontsize=9,
    )
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def front_study(
    problem: Problem,
    objectives: list[str],
    algorithms: list[str],
    runs: int,
    out: Path,
    *,
    population: int,
    generations: int,
    mode: str = "fast",
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run (or finish) the study into out: runs/*.json, study.json, study.md, study.png."""
    for a in algorithms:
        front_algorithm(a)  # ValueError naming the choices
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    say = progress or (lambda s: print(s, file=sys.stderr, flush=True))
    fp = fingerprint(problem, mode)
    states: dict[str, list[dict[str, Any]]] = {a: [] for a in algorithms}
    # run r of every algorithm before run r + 1 of any: an interrupted study stays balanced
    for r in range(runs):
        for a in algorithms:
            settings = {
                "algorithm": a,
                "objectives": list(objectives),
                "population": population,
                "generations": generations,
                "seed": seed + r,
                "mode": mode,
                "alpha": problem.alpha,
                "fingerprint": fp,
            }
            f = out / "runs" / f"{a}-{r:02d}.json"
            if f.exists():
                st = json.loads(f.read_text())
                if st.get("settings") == settings:
                    states[a].append(st)
                    continue
            st = {"settings": settings} | front_values(
                problem,
                objectives,
                algorithm=a,
                population=population,
                generations=generations,
                seed=seed + r,
                mode=mode,
            )
            tmp = f.with_suffix(".tmp")
            tmp.write_text(json.dumps(st))
            tmp.replace(f)
            states[a].append(st)
            say(f"  {a} run {r}: front of {st['front_size']} in {st['wall_seconds']:.1f} s")
    summary: dict[str, Any] = {"problem": problem.name, "objectives": list(objectives)}
    summary |= summarise(states, len(objectives))
    summary["settings"] = {
        "population": population,
        "generations": generations,
        "mode": mode,
        "seed": seed,
        "runs": runs,
        "alpha": problem.alpha,
        "fingerprint": fp,
    }
    (out / "study.json").write_text(json.dumps(summary, indent=1))
    (out / "study.md").write_text(markdown(summary))
    plot_box(summary, out / "study.png")
    return summary
