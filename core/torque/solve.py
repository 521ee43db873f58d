"""Torque-minimising inverse kinematics (paper Eq. opt): the Python API over the compiled solver.

Per target, the configuration that reaches it with the least static joint torque,
1/2 sum_i ||tau_i||^2, within the curvature bounds; the solver is in core.torque.kernels and
scipy's trust-constr reference in core.torque.reference. Results are canonical (kappa >= 0,
theta in [0, 2 pi)).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from core.ik import IKSolution
from core.kinematics import fk as kinematics
from core.torque import statics
from core.torque.kernels import nearest_kernel, solve_batch_kernel
from core.torque.statics import DEFAULT_GRAVITY

# Iterates count as on the manifold below this tip error (cm).
TOL_ON_TARGET = 1e-9
DEFAULT_SEEDS = 8
DEFAULT_POOL = 4096


@dataclass
class TorqueIKResult(IKSolution):
    """Per-target results (P targets, m joints): an IKSolution (canonical kappa, theta (P, m);
    tip (P, 3) cm; residual (P,) cm = |tip - p|; success (P,) residual <= eps; iterations (P,)
    solver iterations summed over seeds, fast: reach + descent steps) plus its torques.

    cost : (P,) N m, sum_i ||tau_i||; half_sq : (P,) N^2 m^2, 1/2 sum_i ||tau_i||^2
    seconds : wall time of the solve, seed generation included
    """

    cost: np.ndarray
    half_sq: np.ndarray
    seconds: float = 0.0

    @property
    def feasible(self) -> bool:
        """Every target reached within eps."""
        return bool(np.all(self.success))

    @property
    def total_cost(self) -> float:
        """Sum over targets of sum_i ||tau_i|| (N m): the total_min_torque objective."""
        return float(np.sum(self.cost))

    def to_dict(self) -> dict:
        """JSON-friendly lists."""
        return {
            **super().to_dict(),
            "cost": self.cost.tolist(),
            "half_sq": self.half_sq.tolist(),
            "seconds": self.seconds,
            "total_cost": self.total_cost,
            "feasible": self.feasible,
        }


def prepare(
    lengths,
    r_min,
    frame0,
    targets,
    seeds=None,
    payload=1.0,
    joint_masses=1.0,
    gravity=DEFAULT_GRAVITY,
):
    """Validated solver inputs, as :func:`min_torque_ik` takes them: (lengths, kmax = 1 / r_min,
    frame0, targets (P, 3), seeds (P, S, 2m) (see :func:`check_seeds`), payload, masses (m,),
    gravity (3,)), contiguous float arrays."""
    lengths = kinematics.check_lengths(lengths)
    m = lengths.shape[0]
    frame0 = statics.check_frame(frame0)
    rm = np.asarray(r_min, dtype=float).reshape(-1)
    if rm.shape == (1,) and m > 1:
        rm = np.full(m, rm[0])
    if rm.shape != (m,) or not np.all(rm > 0):
        raise ValueError(f"r_min must be positive with shape ({m},), got {np.shape(r_min)}")
    tg = np.asarray(targets, dtype=float)
    if tg.ndim == 1 and tg.shape == (3,):
        tg = tg[None, :]
    if tg.ndim != 2 or tg.shape[1] != 3:
        raise ValueError(f"targets must have shape (P, 3), got {np.shape(targets)}")
    if not np.all(np.isfinite(tg)):
        raise ValueError("targets must be finite")
    masses = statics.check_masses(joint_masses, m)
    g = statics.check_gravity(gravity)
    tg = np.ascontiguousarray(tg)
    sd = check_seeds(seeds, lengths, rm, frame0, tg)
    return lengths, 1.0 / rm, frame0, tg, sd, statics.check_payload(payload), masses, g


@lru_cache(maxsize=8)
def _seed_pool(m: int, kmax: tuple[float, ...], pool: int, rng_seed: int):
    """The fixed random pool (pool, m) of signed curvatures and rotations, drawn once: every
    evaluation of a problem seeds from the same pool, only its tips change with the design.
    Also the joint-major kappa, cos theta and sin theta (m, pool) the FK kernel takes."""
    rng = np.random.default_rng(rng_seed)
    kap = rng.uniform(-1.0, 1.0, (pool, m)) * np.asarray(kmax)
    th = rng.uniform(0.0, 2 * np.pi, (pool, m))
    out = (kap, th, *(np.ascontiguousarray(a.T) for a in (kap, np.cos(th), np.sin(th))))
    for a in out:
        a.flags.writeable = False
    return out


def default_seeds(
    lengths, r_min, frame0, targets, n_seeds=DEFAULT_SEEDS, pool=DEFAULT_POOL, rng_seed=0
) -> np.ndarray:
    """Seeds (P, S, 2m) for each target: the S configurations of a fixed random pool whose tips
    are nearest the target (signed kappa uniform in [-1/R_min, 1/R_min], theta in [0, 2 pi)).

    Deterministic for given arguments, so fast and reference solvers can share them.
    """
    lengths = kinematics.check_lengths(lengths)
    frame0 = statics.check_frame(frame0)
    m = lengths.shape[0]
    kmax = 1.0 / np.broadcast_to(np.asarray(r_min, dtype=float).reshape(-1), (m,))
    tg = np.ascontiguousarray(np.atleast_2d(np.asarray(targets, dtype=float)))
    if tg.ndim != 2 or tg.shape[1] != 3:
        raise ValueError(f"targets must have shape (P, 3), got {np.shape(targets)}")
    if int(pool) < 1 or int(n_seeds) < 1:
        raise ValueError(f"pool and n_seeds must be positive, got {pool} and {n_seeds}")
    kap, th, k_t, c_t, s_t = _seed_pool(m, tuple(kmax.tolist()), int(pool), int(rng_seed))
    tips = np.empty((kap.shape[0], 3))
    kinematics.tips_kernel(lengths, k_t, c_t, s_t, frame0, tips)
    idx = np.empty((tg.shape[0], min(int(n_seeds), int(pool))), dtype=np.int64)
    nearest_kernel(tips, tg, idx)
    np.maximum(idx, 0, out=idx)  # too few finite tips (absurd lengths): any pool entry will do
    seeds = np.empty((tg.shape[0], idx.shape[1], 2 * m))
    seeds[:, :, 0::2] = kap[idx]
    seeds[:, :, 1::2] = th[idx]
    return seeds


def check_seeds(seeds, lengths, r_min, frame0, targets):
    """Seeds (P, S, 2m) from the caller's (P, S, 2m) or shared (S, 2m), or default_seeds."""
    m = lengths.shape[0]
    if seeds is None:
        return default_seeds(lengths, r_min, frame0, targets)
    s = np.asarray(seeds, dtype=float)
    p = targets.shape[0]
    if s.ndim == 2 and s.shape[1] == 2 * m:  # one seed set shared by every target
        s = np.broadcast_to(s, (p, *s.shape))
    if s.ndim != 3 or s.shape[0] != p or s.shape[2] != 2 * m or s.shape[1] < 1:
        raise ValueError(f"seeds must have shape ({p}, S, {2 * m}), got {np.shape(seeds)}")
    return np.ascontiguousarray(s)


def result_from_q(lengths, frame0, targets, q, payload, masses, g, eps, iterations, seconds):
    """Canonical configurations and their tip, residual and torques, from signed q (P, 2m)."""
    kap, th = kinematics.canonical(q[:, 0::2], q[:, 1::2])
    tips, taus = statics.tip_and_torques(lengths, kap, th, frame0, payload, masses, g)
    half_sq, cost = statics.torque_objective(taus)
    residual = np.linalg.norm(tips - targets, axis=1)
    return TorqueIKResult(
        kappa=kap,
        theta=th,
        tip=tips,
        residual=residual,
        cost=cost,
        half_sq=half_sq,
        success=residual <= eps,
        iterations=np.asarray(iterations, dtype=np.int64),
        seconds=seconds,
    )


def min_torque_ik(
    lengths,
    r_min,
    frame0,
    targets,
    seeds=None,
    payload=1.0,
    joint_masses=1.0,
    gravity=DEFAULT_GRAVITY,
    eps=1.0,
    max_iter=100,
    tol=TOL_ON_TARGET,
) -> TorqueIKResult:
    """Fast (numba) torque-minimising IK for every target.

    lengths (m, 3) cm; r_min (m,) cm; frame0 (4, 3) from kinematics.base_frame; targets (P, 3)
    cm; seeds (P, S, 2m) signed (kappa, theta) per joint, or (S, 2m) shared, or None for
    :func:`default_seeds`; payload kg; joint_masses kg (scalar or (m,)); gravity (3,) m/s^2.
    A target is a success when the best configuration's tip is within eps (cm); the solver
    itself drives the tip to within tol (cm) of it whenever it can.
    """
    t0 = time.perf_counter()
    lengths, kmax, frame0, tg, sd, payload, masses, g = prepare(
        lengths, r_min, frame0, targets, seeds, payload, joint_masses, gravity
    )
    p, n = tg.shape[0], 2 * lengths.shape[0]
    q = np.zeros((p, n))
    h = np.empty(p)
    res = np.empty(p)
    its = np.zeros(p, dtype=np.int64)
    solve_batch_kernel(
        lengths,
        kmax,
        frame0,
        masses,
        payload,
        g,
        tg,
        sd,
        int(max_iter),
        float(tol),
        q,
        h,
        res,
        its,
    )
    seconds = time.perf_counter() - t0
    return result_from_q(lengths, frame0, tg, q, payload, masses, g, eps, its, seconds)
