"""The in-process ``crdesign`` commands (optimize, study, evaluate, workspace, bench); api.cli
adds the service's commands next to them and is the shipped entry point."""

from __future__ import annotations

import argparse
import json
import sys

from core.run.cli_common import fail, load_kernels, problem_arg, spec_arg

# options whose value is a comma-separated vector that may start with a minus sign
VECTOR_OPTIONS = ("--translate", "--rotate", "--rotation-matrix", "--x", "--surface-normal")
NUMBER_START = set("0123456789.")


def glue_vectors(argv: list[str]) -> list[str]:
    """argv with ``--translate -10,45,-15`` written ``--translate=-10,45,-15``: argparse
    takes a value that starts with "-" and is not one plain number for an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else None
        if arg in VECTOR_OPTIONS and nxt and nxt[0] == "-" and nxt[1:2] in NUMBER_START:
            out.append(f"{arg}={nxt}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def run_settings(spec, args: argparse.Namespace):
    """The run's Settings for spec from the run options (add_run_options) given."""
    from core.run.runner import Settings

    return Settings.for_problem(
        spec,
        algorithm=args.algorithm,
        population=args.population,
        generations=args.generations,
        seed=args.seed,
        mode=args.mode,
    )


def cmd_optimize(args: argparse.Namespace) -> int:
    from pathlib import Path

    from core.spec.counts import count_specs

    try:
        counts = count_specs(args.problem)
        if counts is not None:
            return _optimise_counts(counts, args)
        spec = spec_arg(args.problem)
        if args.objectives:
            return _optimise_front(spec, args)
    except ValueError as exc:
        return fail(str(exc))
    return _optimise(spec, args, Path(args.out) if args.out else None)


def _optimise(spec, args: argparse.Namespace, out, quiet_summary: bool = False) -> int:
    """One run of spec as optimize's options say, its report written to out (None: the
    default folder); the exit status (0 feasible, 1 none, 2 refused)."""
    from pathlib import Path

    from tqdm import tqdm

    from core.problem import check_feasible, objective_kind
    from core.run.report import write_report
    from core.run.runner import LocalEvaluator, Run, run_local
    from core.run.study import fingerprint

    try:
        settings = run_settings(spec, args)
        problem = spec.to_problem()
        if not args.allow_infeasible:
            check_feasible(problem, "--allow-infeasible")
        out = Path(out or f"runs/{problem.name}-{settings.algorithm}-s{settings.seed}")
        state_file = out / "run-state.json"
        if args.resume and state_file.exists():
            run = Run.from_state(problem, json.loads(state_file.read_text()))
            if args.generations is not None:
                run.settings.generations = args.generations
        else:
            run = Run(problem, settings)
    except ValueError as exc:
        return fail(str(exc))
    out.mkdir(parents=True, exist_ok=True)
    s = run.settings
    print(
        f"optimising {problem.name} ({problem.workspace.n_targets} targets, {problem.objective})"
        f" with {s.algorithm}: population {s.population}, {s.generations} generations, "
        f"seed {s.seed}, mode {s.mode}",
        file=sys.stderr,
    )
    unit = objective_kind(problem.objective).unit
    load_kernels(args.quiet, [problem.objective])  # its notice goes before the bar
    bar = tqdm(
        total=s.generations, initial=run.generation, unit="gen", file=sys.stderr, disable=args.quiet
    )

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
    # what the evaluator computes for this problem (4 probe evaluations), as crdesign study
    # records it: two reports with the same fingerprint were scored by the same evaluator
    write_report(run, out, spec.workspace.placement(), fingerprint(problem, s.mode))
    best = run.best_so_far()
    if best is None:
        _print_infeasible(out)
        print(f"wall time {run.wall_seconds:.1f} s; report written to {out}/")
        return 1
    print(
        f"best feasible: {best.objective:.3f} {unit}, reachability {100 * best.reachability:.2f} %",
        file=sys.stderr,
    )
    for name, v in zip(problem.robot.names, best.x, strict=True):
        print(f"  {name:<6} {v:8.3f} cm", file=sys.stderr)
    _print_sizing(out)
    print(f"wall time {run.wall_seconds:.1f} s; report written to {out}/")
    return 0


def _optimise_front(spec, args: argparse.Namespace) -> int:
    """A multi-objective run of spec (--objectives) and its front, written to out."""
    from dataclasses import replace
    from pathlib import Path

    from tqdm import tqdm

    from core.run.front import (
        StateSaver,
        engine_objective,
        front_algorithm,
        parse_objectives,
        run_front,
        write_front,
    )

    names = parse_objectives(args.objectives)
    search = front_algorithm(args.front_algorithm)
    settings = run_settings(spec, args)
    problem = spec.to_problem()
    if args.alpha is not None:
        problem = replace(problem, alpha=float(args.alpha))
    out = Path(args.out or f"runs/{problem.name}-front-s{settings.seed}")
    print(
        f"front of {problem.name} over {', '.join(names)} (reachability >= {problem.alpha:g} "
        f"%): {search.name}, population {settings.population}, {settings.generations} "
        f"generations, seed {settings.seed}, mode {settings.mode}",
        file=sys.stderr,
    )
    load_kernels(args.quiet, [engine_objective(names)])  # its notice goes before the bar
    bar = tqdm(total=settings.generations, unit="gen", file=sys.stderr, disable=args.quiet)

    state_file = out / "front-state.json"

    def write_state(state: dict) -> None:
        tmp = state_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(state))
        tmp.replace(state_file)

    # an interrupted run resumes from its last saved generation (--resume)
    save = StateSaver(write_state, settings.generations)

    def on_generation(r) -> None:
        save(r)
        hv = r.history[-1]["hypervolume"]
        bar.set_postfix_str(f"front {len(r.front)} designs, hypervolume {hv or 0:.6g}")
        bar.n = len(r.history)
        bar.refresh()

    out.mkdir(parents=True, exist_ok=True)
    try:
        result = run_front(
            problem,
            names,
            population=settings.population,
            generations=settings.generations,
            seed=settings.seed,
            mode=settings.mode,
            workers=args.workers,
            on_generation=on_generation,
            algorithm=search.name,
            saved=json.loads(state_file.read_text())
            if args.resume and state_file.exists()
            else None,
        )
    except ValueError as exc:
        return fail(f"{state_file}: {exc}; leave out --resume or give another --out")
    bar.close()
    d = write_front(result, out)
    units = {o["name"]: o["unit"] for o in d["objectives"]}
    print("     " + "  ".join(f"{n} ({units[n]})" for n in names), file=sys.stderr)
    for k, pt in enumerate(d["front"]):
        row = "  ".join(f"{pt['objectives'][n]:>{len(n) + len(units[n]) + 3}.3f}" for n in names)
        print(f"{k + 1:>3}{'*' if k == d['knee'] else ' '} {row}", file=sys.stderr)
    if d["knee"] is not None:
        print(
            "* the knee (nearest the ideal, each objective scaled over the front)", file=sys.stderr
        )
    hv = d["hypervolume"]
    print(
        f"{len(d['front'])} non-dominated feasible designs, hypervolume {hv or 0:.6g}; wall "
        f"time {result.wall_seconds:.1f} s; front written to {out}/"
    )
    return 0 if d["front"] else 1


def _optimise_counts(counts: dict, args: argparse.Namespace) -> int:
    """One run per joint count, each with its own report in out/joints-N/, and the summary
    (result.json, joint_counts.png) in out; 0 when some count has a feasible design."""
    from pathlib import Path

    from core.run.counts import count_folder, write_summary

    name = next(iter(counts.values())).name.rsplit("-", 1)[0]
    out = Path(args.out or f"runs/{name}")
    lo, hi = min(counts), max(counts)
    print(f"{name}: one run per joint count, {lo} to {hi}", file=sys.stderr)
    results = {}
    for n, spec in counts.items():
        folder = count_folder(out, n)
        code = _optimise(spec, args, folder)
        if code == 2:
            print(f"  {n} joints: not run (above)", file=sys.stderr)
            continue
        results[n] = json.loads((folder / "result.json").read_text())
    if not results:
        return fail("no joint count could be run")
    s = write_summary(name, results, out)
    unit = s["problem"]["unit"]
    print(f"{'joints':>6}  {'best':>12}  reachability", file=sys.stderr)
    for row in s["by_joints"]:
        b = row["best"]
        value = "none feasible" if b is None else f"{b['objective']:.3f} {unit}"
        reach = "" if b is None else f"{100 * b['reachability']:.2f} %"
        print(f"{row['joints']:>6}  {value:>12}  {reach}", file=sys.stderr)
    best = s["best"]
    if best is None:
        print("no joint count has a feasible design", file=sys.stderr)
        print(f"summary written to {out}/")
        return 1
    print(f"best: {best['joints']} joints, {best['objective']:.3f} {unit}", file=sys.stderr)
    print(f"summary written to {out}/ (each count's report in {out}/joints-N/)")
    return 0


def _print_sizing(out) -> None:
    from core.handoff.sizing import sizing_lines

    sizing = json.loads((out / "result.json").read_text())["best"].get("motor_sizing")
    if sizing:
        print("\n".join(sizing_lines(sizing)), file=sys.stderr)


def _print_infeasible(out) -> None:
    """What a run that found no feasible design left: its best infeasible design and why
    its missed targets were missed (from the report it wrote)."""
    res = json.loads((out / "result.json").read_text())
    print("no feasible design found", file=sys.stderr)
    best = res.get("best_infeasible")
    if best is None:
        return
    print(
        f"best infeasible: reachability {100 * best['reachability']:.2f} % (alpha "
        f"{res['problem']['alpha']:g} %), {best['objective']:.3f} {res['problem']['unit']}",
        file=sys.stderr,
    )
    why = best.get("unreached", {})
    words = {
        "out_of_reach": "beyond the longest reach of any design",
        "constraints": "reached by this design only without the approach cone and obstacles",
        "design": "within reach, missed by this design",
    }
    for key, text in words.items():
        if why.get(key):
            print(f"  {len(why[key])} targets {text}", file=sys.stderr)


def cmd_evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from core.problem import objective_kind

    try:
        problem = problem_arg(args.problem)
    except ValueError as exc:
        return fail(str(exc))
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
    est = ", estimated: certified far below it" if ev.estimated else ""
    print(f"reachability {100 * ev.reachability:.2f} % (required {problem.alpha:g} %{est})")
    print(f"objective    {ev.objective:.3f} {unit} ({problem.objective})")
    print(f"fitness      {ev.fitness:.3f}")
    print(f"feasible     {'yes' if ev.feasible else 'no'}")
    print(f"time         {ev.seconds:.3f} s")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from core.run.bench import run

    print(json.dumps(run(quick=args.quick, progress=not args.no_progress), indent=2))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from core.handoff.export import export_run

    poses = tuple(p.strip() for p in args.poses.split(",") if p.strip())
    try:
        files = export_run(args.run_dir, args.format, args.units, args.diameter, poses, args.out)
    except (ValueError, RuntimeError) as exc:  # RuntimeError: the STEP kernel is not installed
        return fail(str(exc))
    if args.json:
        print(json.dumps(files, indent=1))
        return 0
    for f in files:
        lo, hi = f["bounds"]
        size = " x ".join(f"{b - a:.4g}" for a, b in zip(lo, hi, strict=True))
        print(
            f"{f['path']}: {f['pose']}, tube {f['diameter']:.4g} {f['units']} across, "
            f"centre line {f['length']:.5g} {f['units']}, box {size} {f['units']}, "
            f"{f['bytes']} bytes"
        )
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from core.handoff.compare import comparison, format_table, load_runs, plot_runs

    try:
        runs = load_runs(args.run_dirs)
    except ValueError as exc:
        return fail(str(exc))
    table = comparison(runs)
    if args.json:
        print(json.dumps(table, indent=1))
    else:
        print(format_table(table))
    png = plot_runs(runs, args.out)
    print(f"convergence curves written to {png}", file=sys.stderr)
    return 0


def add_run_options(o: argparse.ArgumentParser) -> None:
    """The run settings shared by optimize and submit."""
    from core.optim import ALGORITHMS, DEFAULT_ALGORITHM, DEFAULT_GENERATIONS, DEFAULT_POPULATION
    from core.reachability import DEFAULT_MODE, MODES

    o.add_argument("--algorithm", choices=list(ALGORITHMS), help=f"default {DEFAULT_ALGORITHM}")
    o.add_argument(
        "--population", type=int, help=f"designs per generation (default {DEFAULT_POPULATION})"
    )
    o.add_argument(
        "--generations",
        type=int,
        help=f"default: the problem's (the built-ins': 20 or 30), else {DEFAULT_GENERATIONS}",
    )
    o.add_argument("--seed", type=int, default=0)
    o.add_argument("--mode", choices=sorted(MODES), help=f"default {DEFAULT_MODE}")
    o.add_argument(
        "--allow-infeasible",
        action="store_true",
        help="run even when the workspace shows that no design can reach alpha",
    )


def add_commands(sub) -> None:
    """The in-process commands (the service adds its own next to them)."""
    from core.reachability import DEFAULT_MODE, MODES
    from core.run.cli_study import add_study_command
    from core.run.cli_workspace import add_workspace_command
    from core.run.front_algorithms import DEFAULT_FRONT_ALGORITHM, FRONT_ALGORITHMS

    o = sub.add_parser("optimize", help="optimise a design in-process and write a report")
    o.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    add_run_options(o)
    o.add_argument("--workers", type=int, help="processes (default: one per core)")
    o.add_argument("--out", help="report folder (default runs/PROBLEM-ALGORITHM-sSEED)")
    o.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    o.add_argument("--quiet", action="store_true", help="no progress bar")
    o.add_argument(
        "--objectives",
        help="a front instead of one best: two or three of total_length, total_min_torque, "
        "reach (e.g. total_length,reach), searched with --front-algorithm",
    )
    o.add_argument(
        "--front-algorithm",
        choices=list(FRONT_ALGORITHMS),
        default=DEFAULT_FRONT_ALGORITHM,
        help=f"with --objectives: the front search (default {DEFAULT_FRONT_ALGORITHM}; nsga2: "
        "pymoo's NSGA-II at its library defaults)",
    )
    o.add_argument(
        "--alpha",
        type=float,
        help="with --objectives: the lowest reachability on the front, percent (default the "
        "problem's)",
    )
    o.set_defaults(func=cmd_optimize)

    add_study_command(sub)

    e = sub.add_parser("evaluate", help="evaluate one design's reachability and objective")
    e.add_argument("problem", help="built-in problem name or problem spec file (YAML/JSON)")
    e.add_argument("--x", help="design lengths, comma-separated, cm (default: the problem's)")
    e.add_argument(
        "--mode",
        choices=sorted(MODES),
        default=DEFAULT_MODE,
        help=f"default {DEFAULT_MODE}, as optimize reports (paper: the paper's 3,000,000 "
        "samples with IK only near alpha)",
    )
    e.add_argument("--json", action="store_true", help="print the evaluation as JSON")
    e.add_argument("--mask", action="store_true", help="with --json: include the reached mask")
    e.set_defaults(func=cmd_evaluate)

    add_workspace_command(sub)

    from core.handoff.formats import DEFAULT_FORMAT, DEFAULT_UNITS, FORMATS, HOME
    from core.workspace.units import UNITS

    x = sub.add_parser(
        "export",
        help=f"write a run's best design as a CAD model ({', '.join(f.upper() for f in FORMATS)})",
        description="Write the best design of a run directory as a solid tube along its centre "
        "line, one file per pose, in the frame of the workspace's own file (the problem's "
        "placement undone: rotation, translation and scale).",
    )
    x.add_argument("run_dir", help="a folder crdesign optimize (or fetch) wrote")
    x.add_argument(
        "--format",
        choices=FORMATS,
        default=DEFAULT_FORMAT,
        help=f"default {DEFAULT_FORMAT} (exact arcs; needs the cad extra)",
    )
    x.add_argument(
        "--units",
        choices=list(UNITS),
        default=DEFAULT_UNITS,
        help=f"unit of the numbers written (default {DEFAULT_UNITS})",
    )
    x.add_argument(
        "--diameter", type=float, help="tube diameter, cm (default: the shortest bend radius / 5)"
    )
    x.add_argument(
        "--poses", default=HOME, help=f"comma-separated: {HOME} (straight), target ids of poses.csv"
    )
    x.add_argument("--out", help="folder for the files (default RUN_DIR/cad)")
    x.add_argument("--json", action="store_true", help="print what was written as JSON")
    x.set_defaults(func=cmd_export)

    c = sub.add_parser("compare", help="runs side by side: lengths, objective, settings, curves")
    c.add_argument("run_dirs", nargs="+", help="folders crdesign optimize (or fetch) wrote")
    c.add_argument("--out", default="compare.png", help="convergence plot (default compare.png)")
    c.add_argument("--json", action="store_true", help="print the table as JSON")
    c.set_defaults(func=cmd_compare)

    b = sub.add_parser("bench", help="measure speed and accuracy; prints one JSON object")
    b.add_argument("--quick", action="store_true", help="smaller measurement for CI")
    b.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    b.set_defaults(func=cmd_bench)
