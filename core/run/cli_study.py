"""`crdesign study`: repeated seeded runs per algorithm with statistics, of single-objective
searches (core.run.study) or, with --objectives, of front searches scored by hypervolume
(core.run.front_study)."""

from __future__ import annotations

import argparse

from core.run.cli_common import fail, load_kernels, spec_arg


def cmd_study(args: argparse.Namespace) -> int:
    from pathlib import Path

    from core.optim import ALGORITHMS, STUDY_ALGORITHMS
    from core.run.runner import Settings
    from core.run.study import study

    if args.objectives:
        return _front_study(args)
    algorithms = [a.strip() for a in (args.algorithms or "").split(",") if a.strip()]
    algorithms = algorithms or list(STUDY_ALGORITHMS)
    bad = [a for a in algorithms if a not in ALGORITHMS]
    if bad or not algorithms:
        return fail(f"--algorithms takes a comma-separated subset of {', '.join(ALGORITHMS)}")
    if args.runs < 2:
        return fail("--runs must be at least 2 for the statistics")
    try:
        spec = spec_arg(args.problem)
        # one run's settings per algorithm: validates each against the problem's objective
        runs = [
            Settings.for_problem(
                spec,
                algorithm=a,
                population=args.population,
                generations=args.generations,
                mode=args.mode,
            )
            for a in algorithms
        ]
        problem = spec.to_problem()
        out = Path(args.out or f"runs/study-{problem.name}")
        summary = study(
            problem,
            algorithms,
            args.runs,
            out,
            population=runs[0].population,
            generations=runs[0].generations,
            mode=args.mode,
            seed=args.seed,
            workers=args.workers,
        )
    except ValueError as exc:
        return fail(str(exc))
    print((out / "study.md").read_text())
    print(f"study written to {out}/ ({len(summary['table'])} algorithms)")
    return 0


def _front_study(args: argparse.Namespace) -> int:
    """study --objectives: repeated seeded front searches per front algorithm, scored by
    hypervolume (core.run.front_study)."""
    from dataclasses import replace
    from pathlib import Path

    from core.run.front import parse_objectives
    from core.run.front_algorithms import (
        DEFAULT_FRONT_ALGORITHM,
        FRONT_ALGORITHMS,
        REFERENCE_FRONT_ALGORITHM,
        engine_objective,
    )
    from core.run.front_study import front_study
    from core.run.runner import Settings

    default = f"{REFERENCE_FRONT_ALGORITHM},{DEFAULT_FRONT_ALGORITHM}"
    algorithms = [a.strip() for a in (args.algorithms or default).split(",") if a.strip()]
    bad = [a for a in algorithms if a not in FRONT_ALGORITHMS]
    if bad or not algorithms:
        return fail(
            "with --objectives, --algorithms takes a comma-separated subset of "
            f"{', '.join(FRONT_ALGORITHMS)}"
        )
    if args.runs < 2:
        return fail("--seeds must be at least 2 for the statistics")
    try:
        names = parse_objectives(args.objectives)
        spec = spec_arg(args.problem)
        s = Settings.for_problem(
            spec, population=args.population, generations=args.generations, mode=args.mode
        )
        problem = spec.to_problem()
        if args.alpha is not None:
            problem = replace(problem, alpha=float(args.alpha))
        out = Path(args.out or f"runs/front-study-{problem.name}")
        load_kernels(True, [engine_objective(names)])
        front_study(
            problem,
            names,
            algorithms,
            args.runs,
            out,
            population=s.population,
            generations=s.generations,
            mode=args.mode,
            seed=args.seed,
        )
    except ValueError as exc:
        return fail(str(exc))
    print((out / "study.md").read_text())
    print(f"study written to {out}/ (box plot {out}/study.png)")
    return 0


def add_study_command(sub) -> None:
    """The parser of `crdesign study` (the in-process commands' add_commands calls it)."""
    from core.optim import ALGORITHMS, STUDY_ALGORITHMS
    from core.reachability import DEFAULT_MODE, MODES
    from core.run.front_algorithms import DEFAULT_FRONT_ALGORITHM, FRONT_ALGORITHMS

    st = sub.add_parser("study", help="repeated seeded runs per algorithm, with statistics")
    st.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    st.add_argument(
        "--runs",
        "--seeds",
        dest="runs",
        type=int,
        default=20,
        help="runs per algorithm, seeds SEED.. (default 20)",
    )
    st.add_argument(
        "--algorithms",
        help=f"comma-separated, any of {', '.join(ALGORITHMS)} (default: the default, the "
        f"paper's two and the outside peers: {','.join(STUDY_ALGORITHMS)}); with --objectives "
        f"any of {', '.join(FRONT_ALGORITHMS)} (default nsga2,{DEFAULT_FRONT_ALGORITHM})",
    )
    st.add_argument(
        "--objectives",
        help="a front study: two or three of total_length, total_min_torque, reach, each "
        "run's front scored by hypervolume against one reference point",
    )
    st.add_argument(
        "--alpha", type=float, help="with --objectives: the front's lowest reachability, percent"
    )
    st.add_argument("--population", type=int)
    st.add_argument("--generations", type=int)
    st.add_argument("--seed", type=int, default=0, help="seed of run 0 (run r: seed + r)")
    st.add_argument(
        "--mode", choices=sorted(MODES), default=DEFAULT_MODE, help=f"default {DEFAULT_MODE}"
    )
    st.add_argument("--workers", type=int, help="parallel runs (default: one per core)")
    st.add_argument(
        "--out",
        help="study folder (default runs/study-PROBLEM; with --objectives "
        "runs/front-study-PROBLEM)",
    )
    st.set_defaults(func=cmd_study)
