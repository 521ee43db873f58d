"""Several objectives, one front: the trade-off between total length, total minimum torque
and reach (the fraction of targets reached, maximised), searched with one of pymoo's
algorithms (FRONT_ALGORITHMS; by default NSGA-II with Latin hypercube sampling and wider
variation than pymoo's defaults, chosen by ``crdesign study --objectives``, docs/RESULTS.md)
through its ask/tell interface, every design evaluated by the same engine as a single
objective run.

The front holds only feasible designs (reachability >= alpha, so every point's count is
exact and carries its certificates) that no other feasible design evaluated in the run
dominates. With ``reach`` among the objectives, alpha is the lowest reachability the front
goes down to.

Each generation's front is scored by its hypervolume against one reference point fixed for
the run (front_reference): the design bounds' longest total length, the lowest reach a
feasible design may have (alpha), and for the torque, which has no bound, the worst feasible
torque of the first generation that has a feasible design plus 10 %. The knee of a front
(knee) is its point nearest the ideal once every objective is scaled to [0, 1] over the
front. A run resumes from its front_state() (JSON: its evaluations and history) by
replaying pymoo's seeded search over the saved evaluations, to the same front.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from core.handoff.html import front_report_html
from core.handoff.sizing import motor_sizing
from core.problem import Problem, objective_kind
from core.run.front_algorithms import DEFAULT_FRONT_ALGORITHM as DEFAULT_FRONT_ALGORITHM
from core.run.front_algorithms import FRONT_ALGORITHMS as FRONT_ALGORITHMS
from core.run.front_algorithms import REFERENCE_FRONT_ALGORITHM as REFERENCE_FRONT_ALGORITHM
from core.run.front_algorithms import FrontAlgorithm as FrontAlgorithm
from core.run.front_algorithms import engine_objective, front_algorithm
from core.run.report import design_view, plot_design, pyplot
from core.run.runner import EvalRecord, LocalEvaluator

# objective name -> (unit, sense: +1 minimised, -1 maximised)
FRONT_OBJECTIVES = {
    "total_length": ("cm", 1.0),
    "total_min_torque": ("N m", 1.0),
    "reach": ("%", -1.0),
}


def senses(names: list[str]) -> np.ndarray:
    """+1 for each objective minimised, -1 for each maximised: F * senses(names) minimises."""
    return np.array([FRONT_OBJECTIVES[n][1] for n in names])


def objectives_meta(names: list[str]) -> list[dict[str, str]]:
    """The objectives as a result and the service's events give them: name, unit, sense."""
    return [
        {
            "name": n,
            "unit": FRONT_OBJECTIVES[n][0],
            "sense": "max" if FRONT_OBJECTIVES[n][1] < 0 else "min",
        }
        for n in names
    ]


def parse_objectives(text: str) -> list[str]:
    """The objectives of a front from "a,b[,c]"; ValueError naming the choices."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in FRONT_OBJECTIVES]
    if bad or len(names) < 2 or len(set(names)) != len(names):
        raise ValueError(
            f"--objectives: give two or three different names of {', '.join(FRONT_OBJECTIVES)}"
            f" (got {text!r})"
        )
    return names


@dataclass
class FrontRun:
    """A multi-objective run's outcome: every evaluation and the front's indices into it."""

    problem: Problem
    objectives: list[str]
    mode: str = "fast"
    algorithm: str = DEFAULT_FRONT_ALGORITHM
    records: list[EvalRecord] = field(default_factory=list)
    values: list[dict[str, float]] = field(default_factory=list)
    front: list[int] = field(default_factory=list)
    history: list[dict[str, Any]] = field(default_factory=list)
    wall_seconds: float = 0.0
    reference: list[float] | None = None  # minimised, in the objectives' order
    key: dict[str, Any] = field(default_factory=dict)  # problem, objectives, settings


def _values(problem: Problem, names: list[str], rec: EvalRecord) -> dict[str, float]:
    """The objectives of one evaluation; the engine's objective is the torque when the front
    asks for it (its reachability is then exact too), else the length."""
    out = {}
    for n in names:
        if n == "total_length":
            out[n] = float(np.sum(rec.x))
        elif n == "total_min_torque":
            out[n] = rec.objective
        else:
            out[n] = 100.0 * rec.reachability
    return out


def non_dominated(F: np.ndarray) -> np.ndarray:
    """(k,) indices of the rows of F (n, m), all minimised, that no other row dominates
    (pymoo's non-dominated sorting); of identical rows the first is kept."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    if len(F) == 0:
        return np.zeros(0, dtype=int)
    first = NonDominatedSorting().do(F, only_non_dominated_front=True)
    _, unique = np.unique(F[np.sort(first)], axis=0, return_index=True)
    return np.sort(np.sort(first)[unique])


def hypervolume(F: np.ndarray, ref: np.ndarray) -> float:
    """The hypervolume (pymoo's) of the minimised points F against the reference point."""
    from pymoo.indicators.hv import HV

    return 0.0 if len(F) == 0 else float(HV(ref_point=ref)(F))


def front_reference(result: FrontRun, sense: np.ndarray) -> list[float] | None:
    """The run's hypervolume reference point (minimised; module docstring), once the run has
    a feasible design."""
    hi = result.problem.robot.bounds[1]
    feasible = [v for r, v in zip(result.records, result.values, strict=True) if r.feasible]
    if not feasible:
        return None
    ref = []
    for k, n in enumerate(result.objectives):
        if n == "total_length":
            ref.append(float(np.sum(hi)))
        elif n == "reach":
            ref.append(-float(result.problem.alpha))
        else:
            worst = max(v[n] for v in feasible) * sense[k]
            ref.append(float(worst + 0.1 * abs(worst)))
    return ref


def front_hypervolume(result: FrontRun, sense: np.ndarray) -> float | None:
    """The hypervolume of the run's front so far against its reference point (points beyond
    the reference count nothing); None before a feasible design."""
    if result.reference is None:
        return None
    F = np.array([[result.values[i][n] for n in result.objectives] for i in result.front])
    F = F.reshape(-1, len(result.objectives)) * sense
    ref = np.asarray(result.reference)
    return hypervolume(F[np.all(F < ref, axis=1)], ref)


def knee(F: np.ndarray) -> int | None:
    """The row of the minimised front F (n, m) nearest the ideal point once each objective is
    scaled to [0, 1] over F (an objective equal on every row counts nothing)."""
    if len(F) == 0:
        return None
    span = F.max(axis=0) - F.min(axis=0)
    scaled = (F - F.min(axis=0)) / np.where(span > 0, span, 1.0)
    return int(np.argmin(np.linalg.norm(scaled, axis=1)))


def _json_number(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None  # JSON has no infinity: a missed torque


def front_state(result: FrontRun) -> dict[str, Any]:
    """What a resume needs, as JSON: the run's key (problem, objectives, settings), its
    evaluations and its history; run_front(saved=...) replays pymoo's search over them."""
    records = []
    for r in result.records:
        d = asdict(r)
        d["objective"], d["fitness"] = _json_number(r.objective), _json_number(r.fitness)
        records.append(d)
    values = [{n: _json_number(v) for n, v in vals.items()} for vals in result.values]
    return {
        "key": result.key,
        "records": records,
        "values": values,
        "history": result.history,
        "wall_seconds": result.wall_seconds,
        "reference": result.reference,
    }


SAVE_EVERY_S = 10.0  # a front run's state saved at most this often (first and last always)


class StateSaver:
    """on_generation's saving of a front run's state: after its first generation, after its
    last, and at most every SAVE_EVERY_S seconds between. The state holds every evaluation,
    so saving it whole each generation would cost the square of the run's length; a resume
    from an older save replays and evaluates the generations since, to the same front."""

    def __init__(self, save: Any, generations: int):
        self.save, self.generations, self.last = save, generations, -math.inf

    def __call__(self, result: FrontRun) -> None:
        now = time.monotonic()
        if len(result.history) >= self.generations or now - self.last >= SAVE_EVERY_S:
            self.save(front_state(result))
            self.last = now


def _restore(saved: dict[str, Any]) -> tuple[list[EvalRecord], list[dict[str, float]]]:
    inf = float("inf")
    unbounded = {k: inf for k in ("objective", "fitness")}
    records = [
        EvalRecord(**{**d, **{k: v for k, v in unbounded.items() if d[k] is None}})
        for d in saved["records"]
    ]
    values = [{n: inf if v is None else v for n, v in vals.items()} for vals in saved["values"]]
    return records, values


def run_front(
    problem: Problem,
    objectives: list[str],
    *,
    population: int,
    generations: int,
    seed: int,
    mode: str = "fast",
    workers: int | None = None,
    on_generation=None,
    algorithm: str = DEFAULT_FRONT_ALGORITHM,
    saved: dict[str, Any] | None = None,
) -> FrontRun:
    """The front algorithm of that name (FRONT_ALGORITHMS) over the problem's design bounds,
    with the constraint reachability >= alpha; the same seed gives the same run, serially or
    in a pool.

    saved: a front_state() of an earlier run of the same problem, objectives and settings
    (ValueError naming what differs), which goes on to ``generations`` (more than it had:
    run longer): pymoo's search is replayed over the saved generations, each asked design
    checked against the saved one and told the saved evaluation (none is evaluated again),
    and the run ends with the front of one uninterrupted run."""

    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.core.termination import NoTermination
    from pymoo.problems.static import StaticProblem

    engine = engine_objective(objectives)
    if objective_kind(problem.objective).name != engine:
        problem = replace(problem, objective=engine)
    lo, hi = (np.asarray(b, dtype=float) for b in problem.robot.bounds)
    space = PymooProblem(n_var=len(lo), n_obj=len(objectives), n_ieq_constr=1, xl=lo, xu=hi)
    search = front_algorithm(algorithm).make(population)
    search.setup(space, termination=NoTermination(), seed=seed)
    sense = senses(objectives)
    result = FrontRun(problem, list(objectives), mode, algorithm)
    key = {
        "problem": problem.name,
        "targets": problem.workspace.n_targets,
        "alpha": problem.alpha,
        "objectives": list(objectives),
        "algorithm": algorithm,
        "population": population,
        "seed": seed,
        "mode": mode,
    }
    result.key = key

    def tell(pop, recs: list[EvalRecord], vals: list[dict[str, float]]) -> None:
        F = np.array([[v[n] for n in objectives] for v in vals]) * sense
        # the torque of a design that misses a target is infinite: rank it last
        F = np.where(np.isfinite(F), F, 1e12)
        G = np.array([[problem.alpha - 100.0 * r.reachability] for r in recs])
        Evaluator().eval(StaticProblem(space, F=F, G=G), pop)
        search.tell(infills=pop)

    if saved is not None:
        if saved["key"] != key:
            theirs = ", ".join(f"{k} {v}" for k, v in saved["key"].items() if key.get(k) != v)
            raise ValueError(f"the saved run is another one ({theirs})")
        records, values = _restore(saved)
        done = 0
        for g in range(len(saved["history"])):
            pop = search.ask()
            X = np.clip(pop.get("X"), lo, hi)
            recs, vals = records[done : done + len(X)], values[done : done + len(X)]
            if [r.x for r in recs] != X.tolist() or any(r.generation != g for r in recs):
                raise ValueError(
                    f"the saved run does not replay at generation {g} (saved by another "
                    "version of the search?): start it afresh"
                )
            tell(pop, recs, vals)
            done += len(X)
        result.records, result.values = records, values
        result.history = list(saved["history"])
        result.reference, result.wall_seconds = saved["reference"], saved["wall_seconds"]
        result.front = _front(result, sense)
    t0 = time.perf_counter() - result.wall_seconds
    with LocalEvaluator(problem, mode=mode, workers=workers) as ev:
        for g in range(len(result.history), generations):
            pop = search.ask()
            X = np.clip(pop.get("X"), lo, hi)
            recs = ev.map(g, X)
            vals = [_values(problem, objectives, r) for r in recs]
            tell(pop, recs, vals)
            result.records += recs
            result.values += vals
            result.front = _front(result, sense)
            if result.reference is None:
                result.reference = front_reference(result, sense)
            result.history.append(
                {
                    "generation": g,
                    "front_size": len(result.front),
                    "hypervolume": front_hypervolume(result, sense),
                }
            )
            result.wall_seconds = time.perf_counter() - t0
            if on_generation is not None:
                on_generation(result)
    result.wall_seconds = time.perf_counter() - t0
    return result


def _front(result: FrontRun, sense: np.ndarray) -> list[int]:
    feasible = [i for i, r in enumerate(result.records) if r.feasible]
    if not feasible:
        return []
    F = np.array([[result.values[i][n] for n in result.objectives] for i in feasible]) * sense
    return [feasible[k] for k in non_dominated(F)]


# the keys of a design's view (core.run.report.design_view) that are each front point's own
POINT_VIEW = ("objective", "reachability", "reached", "poses")
# reaching poses drawn per front point (a single best has 4): a front of 200 points carries
# 200 of them in its result
FRONT_POSES = 2


def point_view(d: dict[str, Any], k: int) -> dict[str, Any]:
    """The design view of point k of a front's result.json dict: its shared ``view`` with the
    point's reached mask, poses and reachability."""
    pt = d["front"][k]
    engine = engine_objective([o["name"] for o in d["objectives"]])
    own = {"reached": pt["reached"], "poses": pt["poses"], "reachability": pt["reachability"]}
    return {**d["view"], **own, "objective": pt["objectives"][engine]}


def front_dict(result: FrontRun, certify: bool = True) -> dict[str, Any]:
    """The result.json of a front: the problem, the objectives with units, and the front
    (sorted by its first objective), each point re-evaluated for its reached mask, a few of
    its reaching poses and its motor sizing (core.handoff.sizing, as a single best has it),
    with ``view``, what the points' pictures share (point_view puts one together)."""
    p = result.problem
    names = p.robot.names
    sense = senses(result.objectives)
    points = []
    shared: dict[str, Any] | None = None
    for i in sorted(result.front, key=lambda i: result.values[i][result.objectives[0]]):
        rec = result.records[i]
        point: dict[str, Any] = {
            "x": rec.x,
            "lengths": dict(zip(names, rec.x, strict=True)),
            "objectives": result.values[i],
            "reachability": rec.reachability,
            "feasible": rec.feasible,
            "generation": rec.generation,
            "index": rec.index,
        }
        if certify:
            ev = p.evaluate(np.asarray(rec.x), mode=result.mode)
            point["reached"] = ev.reached.astype(int).tolist()
            point["motor_sizing"] = motor_sizing(p, ev)
            view = design_view(p, ev, n_poses=FRONT_POSES)
            point["poses"] = view["poses"]
            if shared is None:  # what every point's picture shares: targets, base, obstacles
                shared = {k: v for k, v in view.items() if k not in POINT_VIEW}
        points.append(point)
    F = np.array([[pt["objectives"][n] for n in result.objectives] for pt in points])
    return {
        "problem": {
            "name": p.name,
            "alpha": p.alpha,
            "design_variables": names,
            "workspace": p.workspace.to_dict(),
        },
        "objectives": objectives_meta(result.objectives),
        "algorithm": result.algorithm,
        "evaluations_done": len(result.records),
        "wall_seconds": result.wall_seconds,
        "history": result.history,
        "reference": result.reference,
        "hypervolume": result.history[-1]["hypervolume"] if result.history else None,
        "knee": knee(F.reshape(-1, len(result.objectives)) * sense),
        "front": points,
        "view": shared,
    }


def write_front(result: FrontRun, out: Path) -> dict[str, Any]:
    """result.json, front.csv, front.png, the first front point's design.png and report.html
    in out."""
    d = front_dict(result)
    out.mkdir(parents=True, exist_ok=True)
    (out / "result.json").write_text(json.dumps(d, indent=1))
    write_front_csv(d, out / "front.csv")
    plot_front(d, out / "front.png")
    if d["front"]:
        plot_design(point_view(d, 0), out / "design.png")
    (out / "report.html").write_text(front_report_html(d, out))
    return d


def write_front_csv(d: dict[str, Any], path: Path) -> None:
    """front.csv of a front's result.json dict: its objectives, reachability and lengths."""
    objectives = [o["name"] for o in d["objectives"]]
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([*objectives, "reachability", *d["problem"]["design_variables"]])
        for pt in d["front"]:
            w.writerow([*(pt["objectives"][n] for n in objectives), pt["reachability"], *pt["x"]])


def write_front_files(d: dict[str, Any], out: Path) -> None:
    """result.json, front.csv, front.png and report.html of a front's result dict (a service
    job's)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "result.json").write_text(json.dumps(d, indent=1))
    write_front_csv(d, out / "front.csv")
    plot_front(d, out / "front.png")
    (out / "report.html").write_text(front_report_html(d, out))


def plot_front(d: dict[str, Any], path: Path) -> None:
    """The front on its first two objectives (a third as the colour), with every point and
    its knee marked."""
    plt = pyplot()
    objs = d["objectives"]
    pts = d["front"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=120)
    if pts:
        a = [p["objectives"][objs[0]["name"]] for p in pts]
        b = [p["objectives"][objs[1]["name"]] for p in pts]
        if len(objs) > 2:
            c = [p["objectives"][objs[2]["name"]] for p in pts]
            sc = ax.scatter(a, b, c=c, cmap="viridis", zorder=3)
            fig.colorbar(sc, label=f"{objs[2]['name']} ({objs[2]['unit']})")
        else:
            ax.plot(a, b, marker="o", color="tab:blue", zorder=3)
        k = d.get("knee")
        if k is not None:
            star = {"s": 220, "marker": "*", "color": "tab:orange", "edgecolor": "black"}
            ax.scatter([a[k]], [b[k]], zorder=4, label=f"knee (point {k + 1})", **star)
            ax.legend(loc="best")
    ax.set_xlabel(f"{objs[0]['name']} ({objs[0]['unit']}, {objs[0]['sense']})")
    ax.set_ylabel(f"{objs[1]['name']} ({objs[1]['unit']}, {objs[1]['sense']})")
    ax.set_title(f"{d['problem']['name']}: {len(pts)} non-dominated feasible designs")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
