"""Run reports: result.json, history.csv, convergence.png, design.png, poses.csv and
report.html in one folder."""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from core.handoff import motor_sizing, pose_rows, write_poses_csv
from core.handoff.html import report_html
from core.handoff.sensitivity import sensitivity
from core.kinematics import centerline
from core.problem import Evaluation, Problem, objective_kind, unreached_reasons
from core.run.runner import Run
from core.workspace import Placement


def best_evaluation(run: Run) -> Evaluation | None:
    """The best feasible design re-evaluated (deterministic) for its mask and certificates;
    without one, the best infeasible design."""
    best = run.best_so_far() or run.best_infeasible()
    if best is None:
        return None
    return run.problem.evaluate(np.asarray(best.x), mode=run.settings.mode)


def result_dict(
    run: Run,
    best_eval: Evaluation | None,
    placement: Placement | None = None,
    with_sensitivity: bool = True,
) -> dict[str, Any]:
    """placement : the workspace file's placement, recorded so that an export can undo it;
    with_sensitivity : add the sensitivity table (2 n_free + 3 more evaluations)."""
    p = run.problem
    best = run.best_so_far()
    names = p.robot.names
    out: dict[str, Any] = {
        "problem": {
            "name": p.name,
            "objective": p.objective,
            "unit": objective_kind(p.objective).unit,
            "alpha": p.alpha,
            "sigma": p.sigma,
            "epsilon": p.epsilon,
            "design_variables": names,
            "lower": list(p.robot.lower),
            "upper": list(p.robot.upper),
            "workspace": p.workspace.to_dict(),
            "constraints": None if p.constraints is None else p.constraints.to_dict(),
            "robot": robot_dict(p),
            "placement": None if placement is None else placement.to_dict(),
        },
        "settings": run.to_state()["settings"],
        "seed": run.settings.seed,
        "generations_done": run.generation,
        "evaluations_done": len(run.evaluations),
        "wall_seconds": run.wall_seconds,
        "best": None,
        "history": run.to_state()["history"],
    }
    # without a feasible design, the best infeasible one (best stays null), with the
    # reasons its missed targets were missed
    key, best = ("best", best) if best is not None else ("best_infeasible", run.best_infeasible())
    if best is not None:
        out[key] = {
            "lengths": dict(zip(names, best.x, strict=True)),
            "x": best.x,
            "objective": best.objective,
            "reachability": best.reachability,
            "feasible": best.feasible,
            "generation": best.generation,
            "index": best.index,
        }
        if best_eval is not None:
            out[key]["reached"] = best_eval.reached.astype(int).tolist()
            # a feasible design's count is always exact (docs/METHOD.md, "Estimated
            # reachability far below alpha"): False, recorded so that readers need not assume
            out[key]["estimated"] = best_eval.estimated
            out[key].update(certificate_directions(p, best_eval))
            if not best.feasible:
                out[key]["unreached"] = unreached_reasons(p, best_eval)
            out[key]["joint_lengths"] = p.robot.lengths_of(best_eval.x).tolist()
            out[key]["motor_sizing"] = motor_sizing(p, best_eval)
            out[key]["poses"] = pose_rows(p, best_eval)
            if with_sensitivity:
                out[key]["sensitivity"] = sensitivity(p, best_eval.x, run.settings.mode)
            out["view"] = design_view(p, best_eval)
    return out


def robot_dict(problem: Problem) -> dict[str, Any]:
    """The robot's fixed data (cm, kg, m/s^2), for an export to rebuild the design."""
    rb = problem.robot
    return {
        "lengths": [list(row) for row in rb.lengths],
        "r_min": list(rb.r_min),
        "base_position": list(rb.base_position),
        "base_tangent": list(rb.base_tangent),
        "base_normal": list(rb.base_normal),
        "payload": rb.payload,
        "joint_masses": rb.masses.tolist(),
        "gravity": list(rb.gravity),
    }


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_convergence(
    histories: dict[str, list[list[dict[str, Any]]]], unit: str, path: Path, title: str
) -> None:
    """Best feasible objective per generation, the mean over runs for each label; with a
    single run, the population's fitness quartile band too. histories: label -> runs ->
    per-generation records (GenerationRecord as dicts)."""
    plt = pyplot()
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for label, runs in histories.items():
        gens = np.arange(len(runs[0]))
        best = np.array(
            [
                [np.nan if h["best_objective"] is None else h["best_objective"] for h in r]
                for r in runs
            ]
        )
        # mean over the runs that have a feasible design by that generation
        counts = np.isfinite(best).sum(axis=0)
        mean = np.where(counts > 0, np.nansum(best, axis=0) / np.maximum(counts, 1), np.nan)
        ax.plot(gens, mean, marker="o", ms=3, label=label or "best feasible")
        if len(histories) == 1 and len(runs) == 1:
            lo = [h["fitness_q25"] for h in runs[0]]
            hi = [h["fitness_q75"] for h in runs[0]]
            ax.fill_between(gens, lo, hi, alpha=0.2, label="population fitness q25-q75")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("generation")
    ax.set_ylabel(f"objective ({unit})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _spread(points: np.ndarray, k: int) -> list[int]:
    """k indices of points far apart (greedy farthest-point order, deterministic)."""
    if len(points) == 0:
        return []
    chosen = [int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))]
    d = np.linalg.norm(points - points[chosen[0]], axis=1)
    while len(chosen) < min(k, len(points)):
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return chosen


def _poses(ev: Evaluation, m: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(kappa, theta) (K, m) of the configuration reported for each target (NaN: none): the
    least-torque one for a torque objective, else the reachability certificate."""
    if ev.torque is not None:
        return np.array(ev.torque["kappa"], dtype=float), np.array(ev.torque["theta"], dtype=float)
    if ev.detail is not None:
        return ev.detail.kappa, ev.detail.theta
    return np.full((k, m), np.nan), np.full((k, m), np.nan)


def certificate_directions(problem: Problem, ev: Evaluation) -> dict[str, Any]:
    """The unit tip tangent of every reached target's configuration ([tx, ty, tz], None for
    a target not reached) and, with an approach constraint, its angle to the target's
    direction (degrees)."""
    from core.constraints import tip_tangents

    rb = problem.robot
    k = problem.workspace.n_targets
    kap, th = _poses(ev, rb.m, k)
    idx = np.flatnonzero(ev.reached & np.all(np.isfinite(kap), axis=1))
    tangents: list[list[float] | None] = [None] * k
    out: dict[str, Any] = {"tip_direction": tangents}
    if not idx.size:
        return out
    tan = tip_tangents(rb.lengths_of(ev.x), kap[idx], th[idx], rb.frame0)
    for i, t in zip(idx, np.round(tan, 9).tolist(), strict=True):
        tangents[i] = t
    ap = problem.constraints.approach if problem.constraints is not None else None
    if ap is not None:
        angles: list[float | None] = [None] * k
        for i, a in zip(idx, ap.angles(tan, idx).tolist(), strict=True):
            angles[i] = round(a, 6)
        out["approach_angle"] = angles
    return out


MAX_VIEW_FACES = 20_000  # larger obstacles are drawn as their bounding boxes


def _obstacle_views(problem: Problem) -> list[dict[str, Any]]:
    import trimesh

    obs = problem.constraints.obstacles if problem.constraints is not None else None
    views = []
    for o in obs.items if obs is not None else ():
        mesh = o.mesh
        if len(mesh.faces) > MAX_VIEW_FACES:
            mesh = trimesh.creation.box(bounds=mesh.bounds)
        views.append(
            {
                "label": o.label,
                "vertices": np.round(np.asarray(mesh.vertices, dtype=float), 4).tolist(),
                "faces": np.asarray(mesh.faces, dtype=int).tolist(),
            }
        )
    return views


def design_view(problem: Problem, ev: Evaluation, n_poses: int = 4) -> dict[str, Any]:
    """What a picture of a design needs, as JSON: targets, reached mask, a few reaching poses
    (centre lines, cm) spread over the workspace, the base; shared by design.png, the
    service's result and the web client."""
    ws = problem.workspace
    rb = problem.robot
    pts = ws.points
    lengths = rb.lengths_of(ev.x)
    kap, th = _poses(ev, rb.m, len(pts))
    ap = problem.constraints.approach if problem.constraints is not None else None
    obs = problem.constraints.obstacles if problem.constraints is not None else None
    reached_idx = np.flatnonzero(ev.reached)
    poses = []
    for i in reached_idx[_spread(pts[reached_idx], n_poses)]:
        if not np.all(np.isfinite(kap[i])):
            continue
        cl = centerline(
            lengths=lengths,
            kappa=kap[i],
            theta=th[i],
            base_position=rb.base_position,
            base_tangent=rb.base_tangent,
            base_normal=rb.base_normal,
        )
        poses.append(
            {
                "target": int(i),
                "points": np.round(cl.points, 4).tolist(),
                "joints": np.round(cl.points[cl.joint_start[:-1]], 4).tolist(),
                "kappa": kap[i].tolist(),
                "theta": th[i].tolist(),
            }
        )
    return {
        "name": problem.name,
        "kind": ws.kind,
        "objective": ev.objective,
        "unit": objective_kind(problem.objective).unit,
        "reachability": ev.reachability,
        "targets": pts.tolist(),
        "reached": ev.reached.astype(int).tolist(),
        "base": list(rb.base_position),
        "base_tangent": rb.frame0[1].tolist(),
        "poses": poses,
        "obstacles": _obstacle_views(problem),
        "directions": None if ap is None else np.round(ap.directions, 6).tolist(),
        "clearance": None if obs is None else obs.clearance,
    }


def plot_design(view: dict[str, Any], path: Path) -> None:
    """3D view: targets reached / missed by the design, robot drawn in reaching poses."""
    plt = pyplot()
    pts = np.asarray(view["targets"], dtype=float)
    r = np.asarray(view["reached"], dtype=bool)
    base = np.asarray(view["base"], dtype=float)
    fig = plt.figure(figsize=(7, 6), dpi=120)
    ax = fig.add_subplot(projection="3d")
    size = 30 if view["kind"] == "points" else 6
    ax.scatter(*pts[r].T, s=size, c="tab:green", alpha=0.35, label=f"reached ({r.sum()})")
    ax.scatter(*pts[~r].T, s=size * 1.5, c="tab:red", alpha=0.9, label=f"missed ({(~r).sum()})")
    for j, pose in enumerate(view["poses"]):
        line = np.asarray(pose["points"])
        ax.plot(
            *line.T,
            color="tab:blue",
            lw=2.5,
            alpha=0.85,
            label="robot centre line" if j == 0 else None,
        )
        ax.scatter(*np.asarray(pose["joints"]).T, c="k", s=12)
    _draw_constraints(ax, view, pts)
    _base_and_frame(ax, pts, base, view.get("base_tangent"))
    ax.set_title(
        f"{view['name']}: objective {view['objective']:.2f} {view['unit']}, "
        f"reachability {100 * view['reachability']:.1f} %"
    )
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _draw_constraints(ax, view: dict[str, Any], pts: np.ndarray) -> None:
    """Obstacles as translucent grey solids, approach directions as short arrows."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    for j, o in enumerate(view.get("obstacles") or []):
        tri = np.asarray(o["vertices"], dtype=float)[np.asarray(o["faces"], dtype=int)]
        ax.add_collection3d(
            Poly3DCollection(
                tri,
                facecolor="0.55",
                edgecolor="0.35",
                linewidths=0.2,
                alpha=0.25,
                label="obstacle" if j == 0 else None,
            )
        )
    dirs = view.get("directions")
    if dirs:
        d = np.asarray(dirs, dtype=float)
        step = max(1, len(d) // 400)
        size = 0.06 * float(np.max(np.ptp(pts, axis=0)) or 1.0)
        ax.quiver(
            *pts[::step].T,
            *d[::step].T,
            length=size,
            color="tab:purple",
            lw=0.8,
            label="approach direction",
        )


def plot_workspace(
    points: np.ndarray,
    path: Path,
    *,
    title: str,
    kind: str = "mesh",
    base: np.ndarray | None = None,
    tangent: np.ndarray | None = None,
    arrows: np.ndarray | None = None,
    arrows_label: str = "approach directions",
) -> None:
    """The targets of a workspace before a run (points (K, 3) cm, robot frame), with the
    robot's base pose: its position and, as an arrow, its tangent. arrows : (K, 3) unit
    vectors, one per target, drawn for at most 400 targets spread over them: ending at the
    target when arrows_label names approach directions, else starting there (normals)."""
    plt = pyplot()
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    fig = plt.figure(figsize=(7, 6), dpi=120)
    ax = fig.add_subplot(projection="3d")
    ax.scatter(
        *pts.T,
        s=30 if kind == "points" else 6,
        c="tab:purple",
        alpha=0.45,
        label=f"targets ({len(pts)})",
    )
    if arrows is not None and len(pts):
        d = np.asarray(arrows, dtype=float).reshape(-1, 3)
        pick = np.unique(np.linspace(0, len(pts) - 1, min(len(pts), 400)).round().astype(int))
        size = 0.08 * max(float(np.ptp(pts, axis=0).max()), 1.0)
        # an approach direction arrives at its target; a normal leaves it
        start = pts[pick] - size * d[pick] if arrows_label.startswith("approach") else pts[pick]
        ax.quiver(
            *start.T,
            *(size * d[pick]).T,
            color="tab:orange",
            linewidth=0.8,
            arrow_length_ratio=0.3,
            label=arrows_label,
        )
    origin = np.zeros(3) if base is None else np.asarray(base, dtype=float)
    _base_and_frame(ax, pts, origin, tangent)
    ax.set_title(title, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _base_and_frame(ax: Any, pts: np.ndarray, base: np.ndarray, tangent: Any) -> None:
    """The base (a square) and its tangent (an arrow) on equal, cubic axes in cm that hold
    the points and the base."""
    ax.scatter(*base[:, None], c="k", marker="s", s=40, label="base")
    allp = np.vstack([pts, base[None]])
    mid = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = 0.5 * float(np.max(allp.max(axis=0) - allp.min(axis=0))) + 5
    if tangent is not None:
        t = np.asarray(tangent, dtype=float)
        t = t / np.linalg.norm(t)
        ax.quiver(
            *base, *(0.4 * half * t), color="k", lw=2, arrow_length_ratio=0.25, label="base tangent"
        )
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_zlabel("z (cm)")


def write_history_csv_rows(history: list[dict[str, Any]], names: list[str], path: Path) -> None:
    """history.csv from per-generation records (dicts)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            [
                "generation",
                "best_objective",
                "best_reachability",
                "fitness_min",
                "fitness_q25",
                "fitness_median",
                "fitness_q75",
                "fitness_max",
                "n_feasible",
                "eval_seconds",
                *[f"best_{n}" for n in names],
            ]
        )
        for h in history:
            best: list[float | None] = list(h["best_x"]) if h["best_x"] else [None] * len(names)
            w.writerow(
                [
                    h["generation"],
                    h["best_objective"],
                    h["best_reachability"],
                    h["fitness_min"],
                    h["fitness_q25"],
                    h["fitness_median"],
                    h["fitness_q75"],
                    h["fitness_max"],
                    h["n_feasible"],
                    round(h["eval_seconds"], 4),
                    *best,
                ]
            )


def write_report_files(result: dict[str, Any], out: str | os.PathLike[str]) -> Path:
    """The report files from a result dict (as result_dict makes, with "view")."""
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "result.json").write_text(json.dumps(result, indent=1))
    names = result["problem"]["design_variables"]
    write_history_csv_rows(result["history"], names, out_dir / "history.csv")
    p = result["problem"]
    plot_convergence(
        {"": [result["history"]]},
        p["unit"],
        out_dir / "convergence.png",
        f"{p['name']}: {result['settings']['algorithm']}",
    )
    if result.get("view"):
        plot_design(result["view"], out_dir / "design.png")
    best = result.get("best") or result.get("best_infeasible") or {}
    if best.get("poses"):
        write_poses_csv(best["poses"], out_dir / "poses.csv")
    (out_dir / "report.html").write_text(report_html(result, out_dir), encoding="utf-8")
    return out_dir


def write_report(
    run: Run,
    out: str | os.PathLike[str],
    placement: Placement | None = None,
    fingerprint: str | None = None,
) -> Path:
    """Write the report files into out (created) and return its path. fingerprint : the
    evaluator's (core.study.fingerprint), recorded in result.json and report.html."""
    res = result_dict(run, best_evaluation(run), placement)
    if fingerprint is not None:
        res["fingerprint"] = fingerprint
    res["state"] = run.to_state()
    return write_report_files(res, out)
