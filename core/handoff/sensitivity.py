"""Sensitivity: the reachability of a design with each length moved by a manufacturing step."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from core.problem import Evaluation, Problem, objective_kind

LENGTH_STEP = 0.1  # cm: +-1 mm on each free length
R_MIN_STEP = 0.005  # +-0.5 % on every joint's bend radius


def reach_problem(problem: Problem) -> Problem:
    """The problem whose evaluation is its reachability only: a torque objective's IK over
    every target is left out (reachability's own IK certifies the targets, as in its runs'
    certificates; the torque IK may reach a few more), a cheap objective is kept."""
    if objective_kind(problem.objective).vectorised is not None:
        return problem
    return dataclasses.replace(problem, objective="total_length")


def sensitivity(problem: Problem, x, mode: str = "fast") -> dict[str, Any]:
    """The reachability of design x (cm) with each free length moved by +-LENGTH_STEP and
    every bend radius scaled by 1 +- R_MIN_STEP, against its own: rows of change,
    reachability (fraction), delta (fraction, moved minus base), feasible, estimated. A
    length moved below 0 is left out."""
    x = np.asarray(x, dtype=float).reshape(-1)
    base_p = reach_problem(problem)

    def ev(p: Problem, design: np.ndarray) -> Evaluation:
        return p.evaluate(design, mode=mode)

    base = ev(base_p, x)
    rows = []

    def row(change: str, e: Evaluation) -> None:
        rows.append(
            {
                "change": change,
                "reachability": e.reachability,
                "delta": e.reachability - base.reachability,
                "feasible": e.feasible,
                "estimated": e.estimated,
            }
        )

    for i, name in enumerate(problem.robot.names):
        for sign in (-1.0, 1.0):
            moved = x.copy()
            moved[i] += sign * LENGTH_STEP
            if moved[i] < 0:
                continue
            row(f"{name} {sign * 10 * LENGTH_STEP:+g} mm", ev(base_p, moved))
    for sign in (-1.0, 1.0):
        f = 1.0 + sign * R_MIN_STEP
        robot = dataclasses.replace(base_p.robot, r_min=tuple(r * f for r in base_p.robot.r_min))
        row(
            f"r_min {100 * sign * R_MIN_STEP:+g} %", ev(dataclasses.replace(base_p, robot=robot), x)
        )
    return {
        "mode": mode,
        "reachability": base.reachability,
        "feasible": base.feasible,
        "length_step_cm": LENGTH_STEP,
        "r_min_step": R_MIN_STEP,
        "rows": rows,
    }
