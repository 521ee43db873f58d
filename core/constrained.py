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
import math
import time
from typing import TYPE_CHECKING

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from core.constraints import (
    TaskConstraints,
    centerline_points,
    config_clear,
    no_geometry,
)
from core.kinematics import BLOCK, check_lengths, check_r_min, forward, tips_block
from core.oriented_ik import WEIGHT, constrained_ik
from core.reachability import MARGIN, MODES, POOL, ModeSettings, Reachability, in_target
from core.reachability import _lookup_table as lookup_table
from core.sampling import iter_samples, samples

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
    lo = -float(MARGIN)
    hx, hy, hz = float(gx - MARGIN), float(gy - MARGIN), float(gz - MARGIN)
    st = np.empty((12, BLOCK))
    for q0 in range(0, n, BLOCK):
        nb = min(BLOCK, n - q0)
        tips_block(lengths, kT, cT, sT, frame0, q0, nb, st)
        for j in range(nb):
            fx = (st[0, j] - origin[0]) * inv_pitch
            fy = (st[1, j] - origin[1]) * inv_pitch
            fz = (st[2, j] - origin[2]) * inv_pitch
            if not (lo <= fx < hx and lo <= fy < hy and lo <= fz < hz):
                continue
            ix = math.floor(fx) + MARGIN
            iy = math.floor(fy) + MARGIN
            iz = math.floor(fz) + MARGIN
            if not (0 <= ix < gx and 0 <= iy < gy and 0 <= iz < gz):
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


def estimate_constrained(
    lengths,
    r_min,
    frame0: np.ndarray,
    ws: Workspace,
    constraints: TaskConstraints,
    *,
    mode: str = "paper",
    seed: int = 0,
    alpha: float = 0.95,
    ik_band_low: float = 0.90,
    eps: float = 1.0,
    settings: ModeSettings | None = None,
) -> Reachability:
    """core.reachability.estimate for a problem with task constraints (same arguments)."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    cfg = settings or MODES[mode]
    t0 = time.perf_counter()
    lengths = check_lengths(lengths)
    m = lengths.shape[0]
    r_min_t = tuple(float(r) for r in check_r_min(r_min, m))
    k_targets = ws.n_targets
    ap, obs = constraints.approach, constraints.obstacles
    oriented = ap is not None
    dirs = ap.directions if ap is not None else np.zeros((k_targets, 3))
    cos_max = ap.cos_max if ap is not None else -2.0
    geo = obs.geometry(False) if obs is not None else no_geometry()
    clr, spc = (obs.clearance, obs.spacing) if obs is not None else (0.0, 1.0)
    lut = lookup_table(ws)
    bins = 6 if oriented and lut.size * 6 <= SEED_CELL_LIMIT else 1
    first_hit = np.full(k_targets, -1, dtype=np.int64)
    cell_sample = np.full((*lut.shape, bins), -1, dtype=np.int64)
    cert_k = np.full((k_targets, m), np.nan)
    cert_t = np.full((k_targets, m), np.nan)
    origin = np.asarray(ws.origin, dtype=float)
    inv_pitch = 1.0 / float(ws.pitch)
    base = (frame0[0], frame0[1], frame0[2])

    seed_k: list[np.ndarray] = []
    seed_t: list[np.ndarray] = []
    pool: tuple[np.ndarray, np.ndarray] | None = None
    chunks = (
        [samples(seed, r_min_t, cfg.n_samples, cfg.sampler)]
        if cfg.cached
        else iter_samples(seed, r_min_t, cfg.n_samples, cfg.sampler)
    )
    seen_cells = 0
    for chunk in chunks:
        constrained_hits(
            lengths, chunk.kappa, chunk.cos, chunk.sin, frame0, origin, inv_pitch, lut,
            first_hit, cell_sample, chunk.start, oriented, dirs, cos_max, obs is not None, geo,
            clr, spc,
        )  # fmt: skip
        lo, hi = chunk.start, chunk.start + chunk.n
        new = np.flatnonzero((first_hit >= lo) & (first_hit < hi))
        if new.size:
            cert_k[new], cert_t[new] = chunk.config(first_hit[new] - lo)
        flat = cell_sample.ravel()
        fresh = np.flatnonzero((flat >= lo) & (flat < hi))
        seen_cells += fresh.size
        if fresh.size:
            kk, tt = chunk.config(flat[fresh] - lo)
            seed_k.append(kk)
            seed_t.append(tt)
        if pool is None:
            pool = chunk.config(np.arange(min(POOL, chunk.n)))
        del chunk
    t_fk = time.perf_counter()

    # replay: the plain forward kinematics for the tip, then the exact constraint checks
    hit = np.flatnonzero(first_hit >= 0)
    reached = np.zeros(k_targets, dtype=bool)
    if hit.size:
        tips = forward(lengths=lengths, kappa=cert_k[hit], theta=cert_t[hit], base_position=base[0],
                       base_tangent=base[1], base_normal=base[2])  # fmt: skip
        ok = in_target(ws, tips, hit, eps)
        ok[ok] = constraints.replay(lengths, cert_k[hit[ok]], cert_t[hit[ok]], frame0, hit[ok])[0]
        reached[hit[ok]] = True
    cert_k[~reached] = np.nan
    cert_t[~reached] = np.nan
    n_fk = int(reached.sum())
    fk_fraction = n_fk / k_targets
    t_verify = time.perf_counter()

    run_ik = cfg.ik_every_miss or ws.kind == "points" or ik_band_low <= fk_fraction < alpha
    n_ik = 0
    missed = np.flatnonzero(~reached)
    if run_ik and missed.size:
        assert pool is not None
        cand_k = np.concatenate([*seed_k, pool[0]])
        cand_t = np.concatenate([*seed_t, pool[1]])
        _, cand_tips, cand_tan = centerline_points(lengths, cand_k, cand_t, frame0)
        # a tip that overflowed cannot seed anything (and a KD tree cannot hold it)
        finite = np.all(np.isfinite(cand_tips), axis=1) & np.all(np.isfinite(cand_tan), axis=1)
        if not finite.all():
            cand_k, cand_t = cand_k[finite], cand_t[finite]
            cand_tips, cand_tan = cand_tips[finite], cand_tan[finite]
        n_first = min(cfg.ik_seeds, cand_k.shape[0])
        n_all = min(cfg.ik_seeds + cfg.ik_retry_seeds, cand_k.shape[0])
        nn = np.zeros((missed.size, n_all), dtype=np.int64)
        if n_all:
            if oriented:
                # nearest in position and direction together: WEIGHT cm per unit of |t - d|
                tree = cKDTree(np.hstack([cand_tips, WEIGHT * cand_tan]))
                query = np.hstack([ws.points[missed], WEIGHT * dirs[missed]])
            else:
                tree = cKDTree(cand_tips)
                query = ws.points[missed]
            _, nn = tree.query(query, k=n_all)
            # a distance that overflows is no neighbour (index n): any seed will do there
            nn = np.minimum(np.asarray(nn).reshape(missed.size, n_all), cand_k.shape[0] - 1)
        box_half = 0.5 * float(ws.pitch) if ws.index is not None else 0.0
        passes = [(missed, nn[:, :n_first])] if n_first else []
        if n_all > n_first > 0:
            passes.append((missed, nn[:, n_first:]))
        for i, (targets, seeds) in enumerate(passes):
            if i == 1:
                if reached.sum() / k_targets < alpha - cfg.retry_band:
                    break
                keep = ~reached[targets]
                targets, seeds = targets[keep], seeds[keep]
                if not targets.size:
                    break
            sol = constrained_ik(
                lengths, r_min_t, frame0, ws.points[targets], cand_k[seeds], cand_t[seeds],
                directions=dirs[targets] if oriented else None,
                max_angle=ap.max_angle if ap is not None else None, obstacles=obs, eps=eps,
                max_iter=cfg.ik_max_iter, box_half=box_half,
            )  # fmt: skip
            got = targets[sol.success]
            reached[got] = True
            cert_k[got] = sol.kappa[sol.success]
            cert_t[got] = sol.theta[sol.success]
            n_ik += int(sol.success.sum())
    t_ik = time.perf_counter()
    return Reachability(
        mode=mode,
        fraction=float(reached.sum()) / k_targets,
        reached=reached,
        kappa=cert_k,
        theta=cert_t,
        n_fk=n_fk,
        n_ik=n_ik,
        fk_fraction=fk_fraction,
        ik_run=bool(run_ik and missed.size > 0),
        n_samples=cfg.n_samples,
        seconds=t_ik - t0,
        timings={
            "fk": t_fk - t0,
            "verify": t_verify - t_fk,
            "ik": t_ik - t_verify,
            "seed_cells": float(seen_cells),
        },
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
