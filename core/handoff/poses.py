"""The pose table: each target's configuration, tip, errors and torques, for a controller."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import numpy as np

from core.constraints import centerline_points, tip_tangents
from core.kinematics import forward_from
from core.problem import Evaluation, Problem
from core.torque.statics import tip_and_torques


def reported_configurations(ev: Evaluation, m: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(kappa, theta) (K, m) of each target's configuration (NaN: none): the least-torque one
    the objective uses for a torque objective, else the reachability certificate; the same
    choice as design.png and the tip directions in result.json."""
    if ev.torque is not None:
        return np.array(ev.torque["kappa"], dtype=float), np.array(ev.torque["theta"], dtype=float)
    if ev.detail is not None:
        return ev.detail.kappa, ev.detail.theta
    return np.full((k, m), np.nan), np.full((k, m), np.nan)


def pose_columns(m: int, approach: bool, obstacles: bool) -> list[str]:
    """The pose table's column names for an m-joint robot and the task's constraints."""
    cols = ["id", "x", "y", "z", "reached"]
    cols += [f"kappa_{i + 1}" for i in range(m)] + [f"theta_{i + 1}" for i in range(m)]
    cols += ["tip_x", "tip_y", "tip_z", "tangent_x", "tangent_y", "tangent_z", "tip_error"]
    if approach:
        cols.append("approach_angle")
    if obstacles:
        cols.append("clearance")
    return cols + [f"torque_{i + 1}" for i in range(m)]


UNITS = {
    "x": "cm",
    "kappa": "1/cm",
    "theta": "rad",
    "tip": "cm",
    "tangent": "unit",
    "tip_error": "cm",
    "approach_angle": "deg",
    "clearance": "cm",
    "torque": "N m",
}


def pose_rows(problem: Problem, ev: Evaluation) -> dict[str, Any]:
    """The pose table of design ev as JSON: {"columns", "units", "rows"}, one row per target
    (workspace order, id = its index). A target without a configuration has None for all
    but its id, position and reached. tip_error : |tip - target| cm; clearance : the least
    distance of the centre line (sampled at the obstacles' spacing) to an obstacle, cm,
    capped at the obstacles' clearance + 1 cm (a value at the cap means at least that);
    torque_i : |tau_i| N m at that configuration."""
    rb = problem.robot
    ws = problem.workspace
    k, m = ws.n_targets, rb.m
    lengths = rb.lengths_of(ev.x)
    frame0 = rb.frame0
    kap, th = reported_configurations(ev, m, k)
    ap = problem.constraints.approach if problem.constraints is not None else None
    obs = problem.constraints.obstacles if problem.constraints is not None else None
    cols = pose_columns(m, ap is not None, obs is not None)
    ids = np.flatnonzero(ev.reached & np.all(np.isfinite(kap), axis=1))
    have: dict[int, list[float]] = {}
    if ids.size:
        tips = forward_from(lengths, kap[ids], th[ids], frame0)
        tan = tip_tangents(lengths, kap[ids], th[ids], frame0)
        err = np.linalg.norm(tips - ws.points[ids], axis=1)
        _, taus = tip_and_torques(
            lengths, kap[ids], th[ids], frame0, rb.payload, rb.masses, rb.gravity
        )
        extra = []
        if ap is not None:
            extra.append(ap.angles(tan, ids))
        if obs is not None:
            pts, _, _ = centerline_points(lengths, kap[ids], th[ids], frame0, obs.spacing)
            d = obs.distances(pts.reshape(-1, 3)).reshape(pts.shape[:2])
            extra.append(d.min(axis=1))
        table = np.column_stack(
            [kap[ids], th[ids], tips, tan, err, *extra, np.linalg.norm(taus, axis=-1)]
        )
        have = {int(i): row for i, row in zip(ids, table.tolist(), strict=True)}
    n_rest = len(cols) - 5
    rows = []
    for i in range(k):
        p = ws.points[i].tolist()
        rows.append([i, *p, bool(ev.reached[i]), *have.get(i, [None] * n_rest)])
    return {"columns": cols, "units": UNITS, "rows": rows}


def write_poses_csv(table: dict[str, Any], path: str | Path) -> Path:
    """poses.csv from a :func:`pose_rows` table (empty cells where a target has no pose)."""
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(table["columns"])
        for row in table["rows"]:
            w.writerow(
                [
                    ""
                    if v is None or (isinstance(v, float) and math.isnan(v))
                    else int(v)
                    if isinstance(v, bool)
                    else repr(v)
                    if isinstance(v, float)
                    else v
                    for v in row
                ]
            )
    return path
