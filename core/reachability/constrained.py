"""Reachability under task constraints: the hybrid estimate of core.reachability with approach
directions and obstacle clearance in every step (docs/METHOD.md, "Task constraints").

A problem without constraints never comes here, so its evaluation is exactly what it was. With
them, the FK pass records a sample as a target's certificate only when its tip is in the
target's cube, its tip tangent lies within max_angle of the target's direction and the distance
field clears its centre line; IK seeds are the first clear sample in each cell (per direction
sextant of the tip tangent when targets are oriented, so that seeds pointing every way are
kept), found by position, or by position and direction together. Every certificate, from the
samples or from IK, is replayed through the plain forward kinematics, the reference tangent
and the exact obstacle distances before it counts.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from core.constraints import (
    TaskConstraints,
    centerline_points,
    no_geometry,
)
from core.ik import WEIGHT, constrained_ik
from core.reachability.hybrid import PositionTask, Reachability

if TYPE_CHECKING:
    from core.problem.robot import Robot
    from core.torque import TorqueIKResult
    from core.workspace import Workspace

SEED_CELL_LIMIT = 2**25  # cells x direction bins of the seed table (8 bytes each)


class ConstrainedTask(PositionTask):
    """What core.reachability.estimate does with task constraints (see the module): the
    constrained FK pass, the exact replay of approach and clearance, seeds nearest in
    position and direction together, and the constrained IK."""

    def __init__(self, constraints: TaskConstraints, ws: Workspace) -> None:
        self.constraints = constraints
        ap, obs = constraints.approach, constraints.obstacles
        self.oriented = ap is not None
        # seeds nearest in direction too need the KD tree (core.reachability.seeds)
        self.cell_seeds = not self.oriented
        self.dirs = ap.directions if ap is not None else np.zeros((ws.n_targets, 3))
        self.max_angle = ap.max_angle if ap is not None else None
        self.obstacles = obs
        self.kernel_args = (
            self.oriented,
            self.dirs,
            ap.cos_max if ap is not None else -2.0,
            obs is not None,
            obs.geometry(False) if obs is not None else no_geometry(),
            *((obs.clearance, obs.spacing) if obs is not None else (0.0, 1.0)),
        )

    def cell_table(self, lut: np.ndarray) -> np.ndarray:
        # per direction sextant when oriented, while the table stays small
        bins = 6 if self.oriented and lut.size * 6 <= SEED_CELL_LIMIT else 1
        return np.full((*lut.shape, bins), -1, dtype=np.int64)

    def replay(self, lengths, kappa, theta, frame0, targets) -> np.ndarray:
        return self.constraints.replay(lengths, kappa, theta, frame0, targets)[0]

    def seed_keys(self, lengths, kappa, theta, frame0) -> np.ndarray:
        _, tips, tangents = centerline_points(lengths, kappa, theta, frame0)
        if not self.oriented:
            return tips
        # nearest in position and direction together: WEIGHT cm per unit of |t - d|
        return np.hstack([tips, WEIGHT * tangents])

    def queries(self, ws: Workspace, targets: np.ndarray) -> np.ndarray:
        if not self.oriented:
            return ws.points[targets]
        return np.hstack([ws.points[targets], WEIGHT * self.dirs[targets]])

    def solve(self, lengths, r_min, frame0, ws, targets, sk, st, *, eps, cfg, box_half):
        return constrained_ik(
            lengths,
            r_min,
            frame0,
            ws.points[targets],
            sk,
            st,
            directions=self.dirs[targets] if self.oriented else None,
            max_angle=self.max_angle,
            obstacles=self.obstacles,
            eps=eps,
            max_iter=cfg.ik_max_iter,
            box_half=box_half,
        )


def keep_constraints(
    res: TorqueIKResult,
    reach: Reachability,
    lengths: np.ndarray,
    robot: Robot,
    targets: np.ndarray,
    constraints: TaskConstraints,
    eps: float,
) -> TorqueIKResult:
    """The least-torque configurations of res, each made to keep the task constraints.

    The torque IK descends on the tip's manifold alone. Where its result leaves the approach
    cone or touches an obstacle, the constrained IK projects it back (tip on the target,
    tangent inside the cone, clear), and the target keeps whichever of that projection and
    its reachability certificate has the lower torque; with neither, it is not reached.
    Every configuration returned as a success passes the exact replay.
    """
    from core.torque import tip_and_torques, torque_objective

    frame0 = robot.frame0
    idx = np.flatnonzero(res.success)
    ok = constraints.replay(lengths, res.kappa[idx], res.theta[idx], frame0, idx)[0]
    bad = idx[~ok]
    if not bad.size:
        return res
    ap = constraints.approach
    sol = constrained_ik(
        lengths,
        robot.r_min,
        frame0,
        targets[bad],
        res.kappa[bad][:, None],
        res.theta[bad][:, None],
        directions=None if ap is None else ap.directions[bad],
        max_angle=None if ap is None else ap.max_angle,
        obstacles=constraints.obstacles,
        eps=eps,
        max_iter=60,
    )

    def costs(kappa: np.ndarray, theta: np.ndarray) -> np.ndarray:
        _, taus = tip_and_torques(
            lengths, kappa, theta, frame0, robot.payload, robot.masses, robot.gravity
        )
        return torque_objective(taus)[1]

    proj_cost = np.where(sol.success, costs(sol.kappa, sol.theta), np.inf)
    cert = reach.reached[bad]
    cert_cost = np.full(bad.size, np.inf)
    if cert.any():
        cert_cost[cert] = costs(reach.kappa[bad[cert]], reach.theta[bad[cert]])
    use_proj = proj_cost <= cert_cost
    kappa, theta = res.kappa.copy(), res.theta.copy()
    cost, success = res.cost.copy(), res.success.copy()
    kappa[bad] = np.where(use_proj[:, None], sol.kappa, reach.kappa[bad])
    theta[bad] = np.where(use_proj[:, None], sol.theta, reach.theta[bad])
    best = np.minimum(proj_cost, cert_cost)
    success[bad] = np.isfinite(best)
    cost[bad] = np.where(np.isfinite(best), best, res.cost[bad])
    return dataclasses.replace(res, kappa=kappa, theta=theta, cost=cost, success=success)
