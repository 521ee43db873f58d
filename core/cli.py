"""The ``crdesign`` command line: evaluate designs and benchmark the engine in-process."""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def _problem(name: str):
    from core.problems import builtin

    return builtin(name)


def cmd_evaluate(args: argparse.Namespace) -> int:
    problem = _problem(args.problem)
    if args.x:
        try:
            x = np.array([float(v) for v in args.x.split(",")])
        except ValueError:
            print(f"error: --x must be comma-separated numbers, got {args.x!r}", file=sys.stderr)
            return 2
    else:
        x = np.asarray(problem.meta["default_design"], dtype=float)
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
    unit = "cm" if problem.objective == "total_length" else "N m"
    print(f"reachability {100 * ev.reachability:.2f} % (required {problem.alpha:g} %)")
    print(f"objective    {ev.objective:.3f} {unit} ({problem.objective})")
    print(f"fitness      {ev.fitness:.3f}")
    print(f"feasible     {'yes' if ev.feasible else 'no'}")
    print(f"time         {ev.seconds:.3f} s")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from core.bench import run

    print(json.dumps(run(quick=args.quick, progress=not args.no_progress), indent=2))
    return 0


def build_parser() -> argparse.ArgumentParser:
    from core.reachability import MODES

    p = argparse.ArgumentParser(prog="crdesign", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("evaluate", help="evaluate one design's reachability and objective")
    e.add_argument("problem", help="built-in problem name")
    e.add_argument("--x", help="design lengths, comma-separated, cm (default: the problem's)")
    e.add_argument("--mode", choices=sorted(MODES), default="paper")
    e.add_argument("--json", action="store_true", help="print the evaluation as JSON")
    e.add_argument("--mask", action="store_true", help="with --json: include the reached mask")
    e.set_defaults(func=cmd_evaluate)

    b = sub.add_parser("bench", help="measure speed and accuracy; prints one JSON object")
    b.add_argument("--quick", action="store_true", help="smaller measurement for CI")
    b.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
