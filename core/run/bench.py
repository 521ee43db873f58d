"""``crdesign bench``: speed and accuracy of the engine on this machine, as one JSON object.

Everything runs on one core (numba kernels here are serial), except the whole runs
(``run_fast_s``: mobile_platform 100 x 20; ``run_torque_s``: spot_welding), which use a pool
of 2 processes as ``crdesign optimize`` does. Accuracy is measured on designs
near the mobile platform's feasibility boundary, where reachability errors decide whether a
design counts as feasible: their total length is scaled until the reference reachability is
close to alpha.
"""

from __future__ import annotations

import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from core.kinematics import base_frame, forward, samples, tips_kernel
from core.optim import DEFAULT_ALGORITHM
from core.problem import Evaluation, Problem
from core.problem.builtins import builtin
from core.reachability import MODES, Reachability, in_target

# lengths proportions of designs to scale towards the feasibility boundary (l_b1 .. l_t3)
DIRECTIONS = (
    (10.0, 25.0, 10.0, 20.0, 10.0, 20.0, 45.0),
    (5.0, 30.0, 6.0, 24.0, 5.0, 24.0, 40.0),
    (20.0, 15.0, 15.0, 15.0, 10.0, 15.0, 50.0),
    (8.0, 28.0, 12.0, 18.0, 8.0, 22.0, 38.0),
    (15.0, 20.0, 5.0, 26.0, 15.0, 10.0, 55.0),
    (25.0, 10.0, 20.0, 10.0, 5.0, 26.0, 36.0),
    (4.0, 32.0, 4.0, 26.0, 4.0, 26.0, 36.0),
)


def _log(progress: bool, msg: str) -> None:
    if progress:
        print(f"[bench] {msg}", file=sys.stderr, flush=True)


def _best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return float(best)


def fk_rate(n: int = 3_000_000, repeats: int = 5) -> float:
    """3-joint FK configurations per second of the compiled kernel (one core)."""
    s = samples(0, (10.22, 8.3, 8.3), n, "uniform")
    lengths = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])
    f0 = base_frame([0, 0, 0], [0, 1, 0], [0, 0, 1])
    out = np.empty((n, 3))
    tips_kernel(lengths, s.kappa[:, :1000], s.cos[:, :1000], s.sin[:, :1000], f0, out[:1000])
    return n / _best_time(lambda: tips_kernel(lengths, s.kappa, s.cos, s.sin, f0, out), repeats)


def false_positives(problem: Problem, x: np.ndarray, r: Reachability) -> int:
    """Reached targets whose certificate, replayed through forward, misses the target."""
    idx = np.flatnonzero(r.reached)
    if idx.size == 0:
        return 0
    rb = problem.robot
    tips = forward(
        lengths=rb.lengths_of(x),
        kappa=r.kappa[idx],
        theta=r.theta[idx],
        base_position=rb.base_position,
        base_tangent=rb.base_tangent,
        base_normal=rb.base_normal,
    )
    return int((~in_target(problem.workspace, tips, idx, problem.epsilon)).sum())


def boundary_designs(problem: Problem, count: int, progress: bool) -> list[np.ndarray]:
    """Designs whose fast-mode reachability is just around alpha (bisection on a scale)."""
    lo_b, hi_b = problem.robot.bounds
    out = []
    for direction in DIRECTIONS[:count]:
        d = np.asarray(direction)

        def reach(s: float, d: np.ndarray = d) -> float:
            return problem.evaluate(np.clip(d * s, lo_b, hi_b), mode="fast").reachability

        a, b = 0.5, 1.6
        for _ in range(12):
            mid = 0.5 * (a + b)
            if reach(mid) >= problem.alpha / 100.0:
                b = mid
            else:
                a = mid
        out.append(np.clip(d * b, lo_b, hi_b))
        _log(progress, f"boundary design {len(out)}: total {out[-1].sum():.2f} cm")
    return out


def torque_figures(progress: bool) -> dict[str, float]:
    from core.torque import min_torque_ik
    from core.torque.reference import min_torque_ik_reference

    p = builtin("spot_welding")
    rb = p.robot
    x = np.asarray(p.default_design, dtype=float)
    lengths = rb.lengths_of(x)
    kw: dict[str, Any] = dict(
        payload=rb.payload, joint_masses=rb.masses, gravity=rb.gravity, eps=p.epsilon
    )
    pts = p.workspace.points
    min_torque_ik(lengths, rb.r_min, rb.frame0, pts[:2], None, **kw)  # compile
    t0 = time.perf_counter()
    fast = min_torque_ik(lengths, rb.r_min, rb.frame0, pts, None, **kw)
    t_fast = time.perf_counter() - t0
    _log(progress, f"torque IK fast: {t_fast:.3f} s for {len(pts)} points")
    t0 = time.perf_counter()
    ref = min_torque_ik_reference(lengths, rb.r_min, rb.frame0, pts, None, **kw)
    t_ref = time.perf_counter() - t0
    _log(progress, f"torque IK trust-constr: {t_ref:.1f} s")
    both = fast.success & ref.success
    gap = (fast.cost[both] - ref.cost[both]) / ref.cost[both] * 100.0
    return {
        "torque_ik_s_per_point": t_fast / len(pts),
        "torque_ref_s_per_point": t_ref / len(pts),
        "torque_gap_pct": float(gap.max()) if gap.size else float("nan"),
        "torque_points_both_solved": int(both.sum()),
        "torque_fast_total_nm": float(fast.cost.sum()),
        "torque_ref_total_nm": float(ref.cost.sum()),
    }


def constrained_false_positives(problem: Problem, ev: Evaluation) -> tuple[int, int]:
    """(reached targets, those whose reported pose fails an exact check) of an evaluation
    of a problem with task constraints: the tip criterion through forward, the approach
    angle through the reference tangent, the clearance through the exact distances. For the
    torque objective the poses checked are the least-torque ones it reports."""
    assert problem.constraints is not None and ev.detail is not None
    x = ev.x
    if ev.torque is not None:
        kap, th = np.array(ev.torque["kappa"]), np.array(ev.torque["theta"])
    else:
        kap, th = ev.detail.kappa, ev.detail.theta
    idx = np.flatnonzero(ev.reached)
    if not idx.size:
        return 0, 0
    rb = problem.robot
    lengths = rb.lengths_of(x)
    tips = forward(
        lengths=lengths,
        kappa=kap[idx],
        theta=th[idx],
        base_position=rb.base_position,
        base_tangent=rb.base_tangent,
        base_normal=rb.base_normal,
    )
    ok = in_target(problem.workspace, tips, idx, problem.epsilon)
    ok &= problem.constraints.replay(lengths, kap[idx], th[idx], rb.frame0, idx)[0]
    return int(idx.size), int((~ok).sum())


def constraint_figures(progress: bool, repeats: int, eval_fast_s: float) -> dict[str, Any]:
    """One fast evaluation of each built-in with task constraints (default design) against
    eval_fast_s (mobile_platform's) and against the same problem without its constraints,
    and the false positives of those evaluations."""
    import dataclasses

    out: dict[str, Any] = {}
    for key, name, plain_name in (
        ("oriented", "spot_welding_oriented", "spot_welding"),
        ("obstacle", "through_hatch", None),
    ):
        p = builtin(name)
        plain = builtin(plain_name) if plain_name else dataclasses.replace(p, constraints=None)
        x = np.asarray(p.default_design, dtype=float)
        p.evaluate(x, mode="fast")  # compiles the constrained kernels
        plain.evaluate(x, mode="fast")
        t = _best_time(lambda p=p, x=x: p.evaluate(x, mode="fast"), repeats)
        t_plain = _best_time(lambda q=plain, x=x: q.evaluate(x, mode="fast"), repeats)
        n, fp = constrained_false_positives(p, p.evaluate(x, mode="fast"))
        out[f"eval_fast_{key}_s"] = t
        out[f"eval_fast_{key}_unconstrained_s"] = t_plain
        out[f"eval_fast_{key}_ratio"] = t / eval_fast_s
        out[f"{key}_false_positives"] = fp
        out[f"{key}_reached"] = n
        _log(
            progress,
            f"{name}: {t:.4f} s ({t / eval_fast_s:.1f}x eval_fast_s, {t / t_plain:.1f}x "
            f"without its constraints); {fp} false positives of {n}",
        )
    return out


def run_figures(
    progress: bool,
    problem: str | Problem = "mobile_platform",
    key: str = "fast",
    best: str = "best_total_cm",
    algorithm: str = DEFAULT_ALGORITHM,
    population: int = 100,
    generations: int = 20,
    workers: int = 2,
) -> dict[str, Any]:
    """One whole run of the built-in problem as ``crdesign optimize`` does it (fast
    reachability, seed 0) over a pool of workers processes, as run_<key>_* figures: wall and
    CPU seconds (this process and the pool's), CPU milliseconds per evaluation, how many
    evaluations there were and the share below alpha - retry_band (those fast mode may
    estimate, where the objective allows it: the torque objective never is), the best
    design's objective (run_<key>_<best>) and whether its evaluation is exact."""
    from core.run.report import best_evaluation
    from core.run.runner import LocalEvaluator, Run, Settings, run_local
    from core.run.warm import warm_up

    p = builtin(problem) if isinstance(problem, str) else problem
    name = p.name
    warm_up()
    settings = Settings(
        algorithm=algorithm, population=population, generations=generations, seed=0, mode="fast"
    )
    run = Run(p, settings)
    cpu0 = time.process_time()
    kids0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    with LocalEvaluator(p, mode="fast", workers=workers) as ev:
        run_local(run, ev, lambda r: _log(progress, f"{name} generation {r.generation}"))
    wall = time.perf_counter() - t0
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = time.process_time() - cpu0 + (kids.ru_utime - kids0.ru_utime)
    cpu += kids.ru_stime - kids0.ru_stime
    n = len(run.evaluations)
    found = best_evaluation(run)
    # only an evaluation below alpha - retry_band can be estimated
    cut = p.alpha / 100.0 - MODES["fast"].retry_band
    low = sum(r.reachability < cut for r in run.evaluations)
    _log(progress, f"{name} run: {wall:.1f} s wall, {cpu:.1f} s CPU, {n} evaluations")
    return {
        f"run_{key}_s": wall,
        f"run_{key}_cpu_s": cpu,
        f"run_{key}_cpu_ms_per_eval": 1000.0 * cpu / max(1, n),
        f"run_{key}_workers": workers,
        f"run_{key}_evaluations": n,
        f"run_{key}_below_band_share": low / max(1, n),
        f"run_{key}_{best}": float("nan") if found is None else found.objective,
        f"run_{key}_best_exact": None if found is None else not found.estimated,
    }


FINE_PITCH = 1.5  # cm: mobile_platform's workspace at half its pitch, 8x the targets
SCALE_JOINTS = 6  # the mobile platform reached by 6 joints (mobile_platform_joints' joint)


def fine_pitch_problem(pitch: float = FINE_PITCH) -> Problem:
    """mobile_platform with its workspace voxelised at pitch (cm) instead of 3."""
    from core.spec import ProblemSpec

    data = ProblemSpec.builtin("mobile_platform").model_dump(mode="json", exclude_none=True)
    data["workspace"]["pitch"] = pitch
    data["name"] = f"mobile_platform-pitch{pitch:g}"
    return ProblemSpec.model_validate(data).to_problem()


def joints_problem(n: int = SCALE_JOINTS) -> Problem:
    """The n-joint robot of the built-in mobile_platform_joints (its joint, its top)."""
    from core.spec.counts import BUILTINS, expand
    from core.spec.load import read_problem_file

    data = read_problem_file(BUILTINS["mobile_platform_joints"])
    data["robot"]["joints"]["count"] = [n, n]
    return expand(data)[n].to_problem()


def scale_figures(progress: bool, repeats: int, eval_fast_s: float, runs: bool) -> dict[str, Any]:
    """What grows with what: one fast evaluation of mobile_platform's default design at the
    fine pitch (eval_fast_fine_pitch_s and its ratio to eval_fast_s, with both target
    counts), and of the 6-joint robot's mid-bounds design (eval_fast_6joint_s); with runs,
    the default run of the 6-joint problem too (run_fast_6joint_*)."""
    fine = fine_pitch_problem()
    x0 = np.asarray(fine.default_design, dtype=float)
    fine.evaluate(x0, mode="fast")  # caches the problem's samples and grids
    t_fine = _best_time(lambda: fine.evaluate(x0, mode="fast"), repeats)
    six = joints_problem()
    lo, hi = (np.asarray(b, dtype=float) for b in six.robot.bounds)
    mid = (lo + hi) / 2.0
    six.evaluate(mid, mode="fast")
    out: dict[str, Any] = {
        "n_targets_fine_pitch": fine.workspace.n_targets,
        "eval_fast_fine_pitch_s": t_fine,
        "eval_fast_fine_pitch_ratio": t_fine / eval_fast_s,
        "eval_fast_6joint_s": _best_time(lambda: six.evaluate(mid, mode="fast"), repeats),
    }
    ratio, n_fine, t_six = (
        out[k] for k in ("eval_fast_fine_pitch_ratio", "n_targets_fine_pitch", "eval_fast_6joint_s")
    )
    _log(
        progress,
        f"scale: fine pitch {t_fine:.4f} s ({ratio:.2f}x, {n_fine} targets), "
        f"6 joints {t_six:.4f} s",
    )
    if runs:
        out.update(run_figures(progress, six, "fast_6joint", "best_total_cm"))
    return out


def cli_figures(repeats: int = 5) -> dict[str, Any]:
    """Start-up of the shipped command: the median wall seconds of ``crdesign --help`` in a
    fresh process (cli_start_s: the parser of every command is built, no engine library is
    loaded) and of a bare ``python -c pass`` beside it (python_start_s), which no code of
    ours can make faster."""
    script = Path(sys.executable).with_name("crdesign")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "api.cli"]

    def median_wall(argv: list[str]) -> float:
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(argv, check=True, capture_output=True, timeout=120)
            walls.append(time.perf_counter() - t0)
        return float(np.median(walls))

    return {
        "cli_start_s": median_wall([*command, "--help"]),
        "python_start_s": median_wall([sys.executable, "-c", "pass"]),
    }


def _cpu_model() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown cpu"


def run(quick: bool = False, progress: bool = True) -> dict[str, Any]:
    res: dict[str, Any] = {
        "machine": f"{platform.machine()} {_cpu_model()}, {os.cpu_count()} cpus",
        "python": platform.python_version(),
        "quick": quick,
    }
    repeats = 3 if quick else 7
    res.update(cli_figures())
    _log(progress, f"cli start {res['cli_start_s']:.3f} s (python {res['python_start_s']:.3f} s)")
    res["fk_configs_per_s"] = fk_rate(1_000_000 if quick else 3_000_000, repeats)
    _log(progress, f"fk {res['fk_configs_per_s'] / 1e6:.1f} M configs/s")

    p = builtin("mobile_platform")
    x0 = np.asarray(p.default_design, dtype=float)
    res["n_targets_mobile_platform"] = p.workspace.n_targets
    for mode in ("paper", "fast"):
        t0 = time.perf_counter()
        p.evaluate(x0, mode=mode)  # compiles kernels and caches the problem's samples
        res[f"setup_{mode}_s"] = time.perf_counter() - t0
        res[f"eval_{mode}_s"] = _best_time(lambda m=mode: p.evaluate(x0, mode=m), repeats)
        _log(progress, f"eval {mode}: {res[f'eval_{mode}_s']:.4f} s")

    designs = boundary_designs(p, 5, progress)
    totals = {k: 0 for k in ("paper_fn", "fast_fn", "paper_fp", "fast_fp", "ref_fp")}
    per_design = []
    for x in designs:
        ref = p.evaluate(x, mode="reference").detail
        assert ref is not None
        row: dict[str, Any] = {"x": np.round(x, 4).tolist(), "reference": ref.fraction}
        totals["ref_fp"] += false_positives(p, x, ref)
        for mode in ("paper", "fast"):
            r = p.evaluate(x, mode=mode).detail
            assert r is not None
            fn = int((ref.reached & ~r.reached).sum())
            totals[f"{mode}_fn"] += fn
            totals[f"{mode}_fp"] += false_positives(p, x, r)
            row[mode] = r.fraction
            row[f"{mode}_fn"] = fn
            row[f"{mode}_extra"] = int((r.reached & ~ref.reached).sum())
        per_design.append(row)
        _log(progress, f"accuracy {row}")
    res.update(
        paper_false_negatives=totals["paper_fn"],
        fast_false_negatives=totals["fast_fn"],
        paper_false_positives=totals["paper_fp"],
        fast_false_positives=totals["fast_fp"],
        reference_false_positives=totals["ref_fp"],
        accuracy_designs=per_design,
        modes={k: vars(v) for k, v in MODES.items()},
    )
    res.update(constraint_figures(progress, repeats, res["eval_fast_s"]))
    res.update(scale_figures(progress, repeats, res["eval_fast_s"], runs=not quick))
    res.update(torque_figures(progress))
    if not quick:
        res.update(run_figures(progress))  # mobile_platform, 100 x 20
        # spot_welding at the paper's budget, 100 x 30
        res.update(run_figures(progress, "spot_welding", "torque", "best_nm", generations=30))
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return res
