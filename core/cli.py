"""The in-process ``crdesign`` commands (optimize, study, evaluate, bench); api.cli adds the
service's commands next to them and is the shipped entry point."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def _problem(arg: str):
    """A built-in problem by name, or a problem spec file (YAML or JSON)."""
    from core.spec import problem_from_arg

    return problem_from_arg(arg)


def _spec(arg: str):
    from core.spec import spec_from_arg

    return spec_from_arg(arg)


def _fail(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def cmd_optimize(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from core.objectives import objective_kind
    from core.report import write_report
    from core.runner import LocalEvaluator, Run, Settings, run_local

    try:
        spec = _spec(args.problem)
        settings = Settings.for_problem(
            spec, algorithm=args.algorithm, population=args.population,
            generations=args.generations, seed=args.seed, mode=args.mode,
        )  # fmt: skip
        problem = spec.to_problem()
        out = Path(args.out or f"runs/{problem.name}-{settings.algorithm}-s{settings.seed}")
        state_file = out / "run-state.json"
        if args.resume and state_file.exists():
            run = Run.from_state(problem, json.loads(state_file.read_text()))
            if args.generations is not None:
                run.settings.generations = args.generations
        else:
            run = Run(problem, settings)
    except ValueError as exc:
        return _fail(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    s = run.settings
    print(
        f"optimising {problem.name} ({problem.workspace.n_targets} targets, {problem.objective})"
        f" with {s.algorithm}: population {s.population}, {s.generations} generations, "
        f"seed {s.seed}, mode {s.mode}",
        file=sys.stderr,
    )
    unit = objective_kind(problem.objective).unit
    bar = tqdm(total=s.generations, initial=run.generation, unit="gen", file=sys.stderr,
               disable=args.quiet)  # fmt: skip

    def on_generation(r: Run) -> None:
        # the state is saved after every generation: an interrupted run resumes from here
        tmp = state_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(r.to_state()))
        tmp.replace(state_file)
        h = r.history[-1]
        rate = len(r.evaluations) / max(r.wall_seconds, 1e-9)
        best = "none yet" if h.best_objective is None else f"{h.best_objective:.2f} {unit}"
        bar.set_postfix_str(f"{rate:.0f} evals/s, best feasible {best}")
        bar.update(1)

    with LocalEvaluator(problem, mode=s.mode, workers=args.workers) as ev:
        run_local(run, ev, on_generation)
    bar.close()
    write_report(run, out)
    best = run.best_so_far()
    if best is None:
        print("no feasible design found", file=sys.stderr)
    else:
        print(f"best feasible: {best.objective:.3f} {unit}, reachability "
              f"{100 * best.reachability:.2f} %", file=sys.stderr)  # fmt: skip
        for name, v in zip(problem.robot.names, best.x, strict=True):
            print(f"  {name:<6} {v:8.3f} cm", file=sys.stderr)
    print(f"wall time {run.wall_seconds:.1f} s; report written to {out}/")
    return 0


def cmd_evaluate(args: argparse.Namespace) -> int:
    from core.objectives import objective_kind

    try:
        problem = _problem(args.problem)
    except ValueError as exc:
        return _fail(str(exc))
    if args.x:
        try:
            x = np.array([float(v) for v in args.x.split(",")])
        except ValueError:
            print(f"error: --x must be comma-separated numbers, got {args.x!r}", file=sys.stderr)
            return 2
    else:
        x = np.asarray(problem.default_design, dtype=float)
    try:
        ev = problem.evaluate(x, mode=args.mode)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(ev.to_dict(mask=args.mask)))
        return 0
    d = ev.detail
    ws = problem.workspace
    print(f"problem      {problem.name} ({ws.n_targets} targets, {ws.kind}, pitch {ws.pitch} cm)")
    for name, v in zip(problem.robot.names, x, strict=True):
        print(f"  {name:<6} {v:8.3f} cm")
    print(f"mode         {args.mode}")
    if d is not None:
        print(
            f"reached      {int(ev.reached.sum())} / {ws.n_targets} "
            f"(FK {d.n_fk}, IK {d.n_ik}; FK alone {100 * d.fk_fraction:.2f} %)"
        )
    unit = objective_kind(problem.objective).unit
    print(f"reachability {100 * ev.reachability:.2f} % (required {problem.alpha:g} %)")
    print(f"objective    {ev.objective:.3f} {unit} ({problem.objective})")
    print(f"fitness      {ev.fitness:.3f}")
    print(f"feasible     {'yes' if ev.feasible else 'no'}")
    print(f"time         {ev.seconds:.3f} s")
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from pathlib import Path

    from core.runner import ALGORITHMS, Settings
    from core.study import study

    algorithms = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    bad = [a for a in algorithms if a not in ALGORITHMS]
    if bad or not algorithms:
        return _fail(f"--algorithms takes a comma-separated subset of {', '.join(ALGORITHMS)}")
    if args.runs < 2:
        return _fail("--runs must be at least 2 for the statistics")
    try:
        spec = _spec(args.problem)
        # one run's settings per algorithm: validates each against the problem's objective
        runs = [
            Settings.for_problem(spec, algorithm=a, population=args.population,
                                 generations=args.generations, mode=args.mode)
            for a in algorithms
        ]  # fmt: skip
        problem = spec.to_problem()
        out = Path(args.out or f"runs/study-{problem.name}")
        summary = study(
            problem, algorithms, args.runs, out, population=runs[0].population,
            generations=runs[0].generations, mode=args.mode, seed=args.seed,
            workers=args.workers,
        )  # fmt: skip
    except ValueError as exc:
        return _fail(str(exc))
    print((out / "study.md").read_text())
    print(f"study written to {out}/ ({len(summary['table'])} algorithms)")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from core.bench import run

    print(json.dumps(run(quick=args.quick, progress=not args.no_progress), indent=2))
    return 0


def add_run_options(o: argparse.ArgumentParser) -> None:
    """The run settings shared by optimize and submit."""
    from core.reachability import MODES
    from core.runner import (
        ALGORITHMS,
        DEFAULT_ALGORITHM,
        DEFAULT_GENERATIONS,
        DEFAULT_MODE,
        DEFAULT_POPULATION,
    )  # fmt: skip

    o.add_argument("--algorithm", choices=ALGORITHMS, help=f"default {DEFAULT_ALGORITHM}")
    o.add_argument(
        "--population", type=int, help=f"designs per generation (default {DEFAULT_POPULATION})"
    )
    o.add_argument(
        "--generations", type=int,
        help=f"default: the problem's (the built-ins': 20 or 30), else {DEFAULT_GENERATIONS}",
    )  # fmt: skip
    o.add_argument("--seed", type=int, default=0)
    o.add_argument("--mode", choices=sorted(MODES), help=f"default {DEFAULT_MODE}")


def add_commands(sub) -> None:
    """The in-process commands (the service adds its own next to them)."""
    from core.reachability import MODES

    o = sub.add_parser("optimize", help="optimise a design in-process and write a report")
    o.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    add_run_options(o)
    o.add_argument("--workers", type=int, help="processes (default: one per core)")
    o.add_argument("--out", help="report folder (default runs/PROBLEM-ALGORITHM-sSEED)")
    o.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    o.add_argument("--quiet", action="store_true", help="no progress bar")
    o.set_defaults(func=cmd_optimize)

    st = sub.add_parser("study", help="repeated seeded runs per algorithm, with statistics")
    st.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    st.add_argument("--runs", type=int, default=20)
    st.add_argument("--algorithms", default="eda,ga,eda-select,ga-select")
    st.add_argument("--population", type=int)
    st.add_argument("--generations", type=int)
    st.add_argument("--seed", type=int, default=0, help="seed of run 0 (run r: seed + r)")
    st.add_argument("--mode", choices=sorted(MODES), default="fast")
    st.add_argument("--workers", type=int, help="parallel runs (default: one per core)")
    st.add_argument("--out", help="study folder (default runs/study-PROBLEM)")
    st.set_defaults(func=cmd_study)

    e = sub.add_parser("evaluate", help="evaluate one design's reachability and objective")
    e.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    e.add_argument("--x", help="design lengths, comma-separated, cm (default: the problem's)")
    e.add_argument("--mode", choices=sorted(MODES), default="paper")
    e.add_argument("--json", action="store_true", help="print the evaluation as JSON")
    e.add_argument("--mask", action="store_true", help="with --json: include the reached mask")
    e.set_defaults(func=cmd_evaluate)

    b = sub.add_parser("bench", help="measure speed and accuracy; prints one JSON object")
    b.add_argument("--quick", action="store_true", help="smaller measurement for CI")
    b.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    b.set_defaults(func=cmd_bench)
