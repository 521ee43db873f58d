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
from numba import njit

from core.constraints import (
    TaskConstraints,
    centerline_points,
    config_clear,
    no_geometry,
)
from core.kinematics import BLOCK, tips_block
from core.oriented_ik import WEIGHT, constrained_ik
from core.reachability import PositionTask, Reachability, estimate, tip_cell

if TYPE_CHECKING:
    from core.problem import Robot
    from core.torque_ik import TorqueIKResult
    from core.workspace import Workspace

SEED_CELL_LIMIT = 2**25  # cells x direction bins of the seed table (8 bytes each)


@njit(cache=True, inline="always")
def _direction_bin(tx, ty, tz, bins):  # pragma: no cover - numba
    """Which of the six sextants (+-x, +-y, +-z: the largest component) t points into."""
    if bins == 1:
        return 0
    ax, ay, az = abs(tx), abs(ty), abs(tz)
    if ax >= ay and ax >= az:
        return 0 if tx >= 0 else 1
    if ay >= az:
        return 2 if ty >= 0 else 3
    return 4 if tz >= 0 else 5


@njit(cache=True)
def constrained_hits(
    lengths, kT, cT, sT, frame0, origin, inv_pitch, lut, first_hit, cell_sample, offset,
    oriented, dirs, cos_max, has_obst, geo, clearance, spacing,
):  # fmt: skip # pragma: no cover - numba
    """The FK-and-bin pass of core.reachability.fk_hits with the task constraints.

    Same arguments as fk_hits, and: cell_sample (gx, gy, gz, bins); oriented, dirs (K, 3)
    target directions, cos_max; has_obst, geo, clearance, spacing: see
    constraints.config_clear. The tips and tip tangents come a block at a time from
    kinematics.tips_block (rows 0:3 and 3:6 of its state); a sample's clearance is checked
    only when it would be recorded.
    """
    gx, gy, gz, bins = cell_sample.shape
    if (
        origin.shape[0] != 3
        or lut.shape[0] != gx
        or lut.shape[1] != gy
        or lut.shape[2] != gz
        or dirs.shape[1] != 3
    ):
        raise ValueError("constrained_hits: array shapes do not match")
    if oriented and dirs.shape[0] != first_hit.shape[0]:
        raise ValueError("constrained_hits: dirs must have one row per target")
    n = kT.shape[1]
    n_targets = first_hit.shape[0]
    st = np.empty((12, BLOCK))
    for q0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - q0)
        tips_block(lengths, kT, cT, sT, frame0, q0, nb, st)
        for j in range(nb):
            ix, iy, iz = tip_cell(st, j, origin, inv_pitch, gx, gy, gz)
            if ix < 0:
                continue
            tx, ty, tz = st[3, j], st[4, j], st[5, j]
            b = _direction_bin(tx, ty, tz, bins)
            need_seed = cell_sample[ix, iy, iz, b] < 0
            t = lut[ix, iy, iz]
            need_hit = 0 <= t < n_targets and first_hit[t] < 0
            if need_hit and oriented:
                need_hit = tx * dirs[t, 0] + ty * dirs[t, 1] + tz * dirs[t, 2] >= cos_max
            if not (need_seed or need_hit):
                continue
            q = q0 + j
            if has_obst and not config_clear(
                lengths, kT[:, q], cT[:, q], sT[:, q], frame0, geo, clearance, spacing
            ):
                continue
            g = offset + q
            if need_seed:
                cell_sample[ix, iy, iz, b] = g
            if need_hit:
                first_hit[t] = g


class ConstrainedTask(PositionTask):
    """What core.reachability.estimate does with task constraints (see the module): the
    constrained FK pass, the exact replay of approach and clearance, seeds nearest in
    position and direction together, and the constrained IK."""

    def __init__(self, constraints: TaskConstraints, ws: Workspace) -> None:
        self.constraints = constraints
        ap, obs = constraints.approach, constraints.obstacles
        self.oriented = ap is not None
        self.dirs = ap.directions if ap is not None else np.zeros((ws.n_targets, 3))
        self.cos_max = ap.cos_max if ap is not None else -2.0
        self.max_angle = ap.max_angle if ap is not None else None
        self.obstacles = obs
        self.geo = obs.geometry(False) if obs is not None else no_geometry()
        self.clr, self.spc = (obs.clearance, obs.spacing) if obs is not None else (0.0, 1.0)

    def cell_table(self, lut: np.ndarray) -> np.ndarray:
        # per direction sextant when oriented, while the table stays small
        bins = 6 if self.oriented and lut.size * 6 <= SEED_CELL_LIMIT else 1
        return np.full((*lut.shape, bins), -1, dtype=np.int64)

    def fk(self, lengths, chunk, frame0, origin, inv_pitch, lut, first_hit, cell_sample):
        constrained_hits(
            lengths, chunk.kappa, chunk.cos, chunk.sin, frame0, origin, inv_pitch, lut,
            first_hit, cell_sample, chunk.start, self.oriented, self.dirs, self.cos_max,
            self.obstacles is not None, self.geo, self.clr, self.spc,
        )  # fmt: skip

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
            lengths, r_min, frame0, ws.points[targets], sk, st,
            directions=self.dirs[targets] if self.oriented else None,
            max_angle=self.max_angle, obstacles=self.obstacles, eps=eps,
            max_iter=cfg.ik_max_iter, box_half=box_half,
        )  # fmt: skip


def estimate_constrained(
    lengths, r_min, frame0: np.ndarray, ws: Workspace, constraints: TaskConstraints, **kw
) -> Reachability:
    """core.reachability.estimate (same keyword arguments) under these task constraints."""
    return estimate(lengths, r_min, frame0, ws, task=ConstrainedTask(constraints, ws), **kw)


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
    from core.statics import tip_and_torques, torque_objective

    frame0 = robot.frame0
    idx = np.flatnonzero(res.success)
    ok = constraints.replay(lengths, res.kappa[idx], res.theta[idx], frame0, idx)[0]
    bad = idx[~ok]
    if not bad.size:
        return res
    ap = constraints.approach
    sol = constrained_ik(
        lengths, robot.r_min, frame0, targets[bad], res.kappa[bad][:, None],
        res.theta[bad][:, None], directions=None if ap is None else ap.directions[bad],
        max_angle=None if ap is None else ap.max_angle, obstacles=constraints.obstacles,
        eps=eps, max_iter=60,
    )  # fmt: skip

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
