"""Position inverse kinematics: batched damped least squares seeded from nearby FK samples.

The solver works in the signed-curvature form (|kappa_i| <= 1/R_min,i, theta free; see
core.kinematics), where a straight spine is an interior point rather than a bound, with the
curvature scaled by 1/R_min so that both kinds of variable move a tip by tens of cm per unit.
Steps are Levenberg-Marquardt-damped and clipped to the bounds, with a curvature already at
its bound held there (its column dropped) while the descent direction points outwards; a seed
stops when the tip is within the stop tolerance, when it stagnates, when its recent pace
cannot close the gap within its budget, or after max_iter steps, and a target stops at its
first successful seed. Results are returned in canonical form (kappa >= 0).

A voxel target is a cube, not a point: with ``box_half`` > 0 the solver drives the tip into
the cube (aiming at a slightly smaller one so that the tip ends strictly inside), which is
what an FK sample landing in the cube shows too. A cube whose centre lies just beyond the
robot's reach can then be reached by IK exactly as it can by sampling.

The torque-minimising solvers live in core.torque.solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from core.kinematics import (
    canonical,
    check_lengths,
    check_r_min,
    copy_mat,
    copy_vec,
    forward_from,
    tip_and_jacobian_into,
)

DEFAULT_EPSILON = 1.0  # cm: a target counts as reached within this of its centre


@dataclass
class IKSolution:
    """Batched IK result for P targets (robotics-toolbox style: failure is success=False).

    kappa, theta : (P, m) canonical configuration (kappa >= 0, theta in [0, 2 pi))
    tip : (P, 3) cm, residual : (P,) cm distance tip-target, success : (P,) residual <= eps
    (or, for cube targets, the tip inside the cube)
    iterations : (P,) steps used over all seeds tried
    """

    kappa: np.ndarray
    theta: np.ndarray
    tip: np.ndarray
    residual: np.ndarray
    success: np.ndarray
    iterations: np.ndarray

    def to_dict(self) -> dict:
        return {
            "kappa": self.kappa.tolist(),
            "theta": self.theta.tolist(),
            "tip": self.tip.tolist(),
            "residual": self.residual.tolist(),
            "success": self.success.tolist(),
            "iterations": self.iterations.tolist(),
        }


@njit(cache=True, inline="always")
def _box_gap(x, y, z, px, py, pz, half):  # pragma: no cover - numba
    """Vector from (x, y, z) to the nearest point of the cube of half-width half around p."""
    ex = min(max(x, px - half), px + half) - x
    ey = min(max(y, py - half), py + half) - y
    ez = min(max(z, pz - half), pz + half) - z
    return ex, ey, ez, math.sqrt(ex * ex + ey * ey + ez * ez)


@njit(cache=True, inline="always")
def _done(tip, px, py, pz, box_ok, stop_tol):  # pragma: no cover - numba
    dx, dy, dz = tip[0] - px, tip[1] - py, tip[2] - pz
    if dx * dx + dy * dy + dz * dz <= stop_tol * stop_tol:
        return True
    return box_ok > 0.0 and abs(dx) < box_ok and abs(dy) < box_ok and abs(dz) < box_ok


@njit(cache=True, inline="always")
def chain_reach(lengths):  # pragma: no cover - numba
    """cm, the straight robot's length: no target farther from the base can be reached."""
    reach = 0.0
    for i in range(lengths.shape[0]):
        reach += lengths[i, 0] + lengths[i, 1] + lengths[i, 2]
    return reach


@njit(cache=True, inline="always")
def load_seed(seeds_k, seeds_t, p, s, k, th):  # pragma: no cover - numba
    """Seed s of target p into k, th."""
    for i in range(k.shape[0]):
        k[i] = seeds_k[p, s, i]
        th[i] = seeds_t[p, s, i]


@njit(cache=True, inline="always")
def damp(lam2, accepted):  # pragma: no cover - numba
    """Levenberg-Marquardt damping after a step: (next lam2, whether the seed gives up)."""
    if accepted:
        return max(lam2 * 0.25, 1e-6), False
    lam2 *= 8.0
    return lam2, lam2 > 1e8


@njit(cache=True, inline="always")
def stalled(err, last_check, give_up, steps_left, floor):  # pragma: no cover - numba
    """The check every 8 steps: a seed stops when it made less than 2 % progress since the
    last check (a local minimum or a miss), or, with give_up > 0, when give_up times that
    pace over the steps left cannot bring err down to floor (a converging miss slows down,
    a hit speeds up)."""
    if err > 0.98 * last_check:
        return True
    pace = give_up * (last_check - err) / 8.0
    return give_up > 0.0 and err - pace * steps_left > floor


@njit(cache=True, inline="always")
def keep_best(done, err, best, k, th, out_k, out_t, p):  # pragma: no cover - numba
    """A seed's end: its configuration becomes target p's answer if it is the best so far
    (a seed that is done counts as error 0); returns the best error."""
    if done:
        err = 0.0
    if err < best:
        best = err
        for i in range(k.shape[0]):
            out_k[p, i] = k[i]
            out_t[p, i] = th[i]
    return best


@njit(cache=True, inline="always")
def seeds_to_try(frame0, px, py, pz, box_ok, reach, stop_tol, n_seeds):  # pragma: no cover
    """How many seeds a target gets: none when even its cube's nearest point lies farther
    from the base than the straight robot reaches, else all n_seeds."""
    dist0 = _box_gap(frame0[0, 0], frame0[0, 1], frame0[0, 2], px, py, pz, box_ok)[3]
    return 0 if dist0 > reach + stop_tol else n_seeds


@njit(cache=True, inline="always")
def paced_out(it, max_iter, err, last_check, give_up, floor):  # pragma: no cover - numba
    """After step it: (whether the seed stops, the error the next check compares with); the
    check (stalled) runs every 8 steps."""
    if it % 8 != 7:
        return False, last_check
    if stalled(err, last_check, give_up, max_iter - it - 1, floor):
        return True, last_check
    return False, err


@njit(cache=True)
def scratch(m, rows):  # pragma: no cover - numba
    """A solver's work arrays for m joints and rows residual rows: tip (3,), the Jacobian
    and the accepted point's (rows, 2m), the chain's terms (m, 15), the configuration
    (kappa, theta) and the trial one (m,) each."""
    jac = np.empty((rows, 2 * m))
    return (
        np.empty(3),
        jac,
        np.empty_like(jac),
        np.empty((m, 15)),
        np.empty(m),
        np.empty(m),
        np.empty(m),
        np.empty(m),
    )


@njit(cache=True)
def _dls_batch(
    lengths,
    kmax,
    frame0,
    targets,
    seeds_k,
    seeds_t,
    stop_tol,
    box_aim,
    box_ok,
    max_iter,
    out_k,
    out_t,
    out_r,
    out_it,
    give_up,
    next_seed_within,
):  # pragma: no cover - numba
    m = lengths.shape[0]
    n_dof = 2 * m
    n_targets = targets.shape[0]
    if (
        lengths.shape[1] != 3
        or kmax.shape[0] != m
        or targets.shape[1] != 3
        or seeds_k.shape[0] != n_targets
        or seeds_k.shape[2] != m
        or seeds_t.shape != seeds_k.shape
        or out_k.shape[0] != n_targets
        or out_k.shape[1] != m
        or out_t.shape != out_k.shape
        or out_r.shape[0] != n_targets
        or out_it.shape[0] != n_targets
    ):
        raise ValueError("position IK kernel: array shapes do not match")
    reach = chain_reach(lengths)
    # jac_ok: the Jacobian at the accepted point, kept for rejections
    tip, jac, jac_ok, sc, k, th, k2, th2 = scratch(m, 3)
    for p in range(targets.shape[0]):
        px, py, pz = targets[p, 0], targets[p, 1], targets[p, 2]
        best = np.inf
        iters = 0
        out_k[p, :] = 0.0
        out_t[p, :] = 0.0
        n_seeds = seeds_to_try(frame0, px, py, pz, box_ok, reach, stop_tol, seeds_k.shape[1])
        for s in range(n_seeds):
            load_seed(seeds_k, seeds_t, p, s, k, th)
            tip_and_jacobian_into(lengths, k, th, frame0, tip, jac, sc)
            ex, ey, ez, err = _box_gap(tip[0], tip[1], tip[2], px, py, pz, box_aim)
            done = _done(tip, px, py, pz, box_ok, stop_tol)
            lam2 = 1.0
            last_check = err
            for it in range(max_iter):
                if done:
                    break
                iters += 1
                copy_mat(jac_ok, jac)
                # scale kappa columns by kmax: the solver moves u = kappa / kmax in [-1, 1]
                for i in range(m):
                    for r in range(3):
                        jac[r, 2 * i] *= kmax[i]
                    # active set: a curvature at its bound whose descent direction points out
                    # of the bounds is held there, so the other variables take the whole step
                    # instead of a clipped one
                    u0 = k[i] / kmax[i]
                    if abs(u0) >= 1.0 - 1e-12:
                        g = jac[0, 2 * i] * ex + jac[1, 2 * i] * ey + jac[2, 2 * i] * ez
                        if g * u0 > 0.0:
                            jac[0, 2 * i] = 0.0
                            jac[1, 2 * i] = 0.0
                            jac[2, 2 * i] = 0.0
                # (J J^T + lam^2 I) y = e, dq = J^T y ; 3x3 SPD solved by Cholesky
                a00 = lam2
                a01 = 0.0
                a02 = 0.0
                a11 = lam2
                a12 = 0.0
                a22 = lam2
                for c in range(n_dof):
                    j0, j1, j2 = jac[0, c], jac[1, c], jac[2, c]
                    a00 += j0 * j0
                    a01 += j0 * j1
                    a02 += j0 * j2
                    a11 += j1 * j1
                    a12 += j1 * j2
                    a22 += j2 * j2
                l00 = math.sqrt(a00)
                l10 = a01 / l00
                l20 = a02 / l00
                l11 = math.sqrt(a11 - l10 * l10)
                l21 = (a12 - l20 * l10) / l11
                l22 = math.sqrt(max(a22 - l20 * l20 - l21 * l21, 1e-300))
                z0 = ex / l00
                z1 = (ey - l10 * z0) / l11
                z2 = (ez - l20 * z0 - l21 * z1) / l22
                y2 = z2 / l22
                y1 = (z1 - l21 * y2) / l11
                y0 = (z0 - l10 * y1 - l20 * y2) / l00
                for i in range(m):
                    du = jac[0, 2 * i] * y0 + jac[1, 2 * i] * y1 + jac[2, 2 * i] * y2
                    dth = jac[0, 2 * i + 1] * y0 + jac[1, 2 * i + 1] * y1 + jac[2, 2 * i + 1] * y2
                    u = k[i] / kmax[i] + du
                    u = min(1.0, max(-1.0, u))
                    k2[i] = u * kmax[i]
                    th2[i] = th[i] + dth
                tip_and_jacobian_into(lengths, k2, th2, frame0, tip, jac, sc)
                fx, fy, fz, err2 = _box_gap(tip[0], tip[1], tip[2], px, py, pz, box_aim)
                accepted = err2 < err
                if accepted:
                    copy_vec(k, k2)
                    copy_vec(th, th2)
                    ex, ey, ez, err = fx, fy, fz, err2
                    done = _done(tip, px, py, pz, box_ok, stop_tol)
                else:
                    copy_mat(jac, jac_ok)  # back to the accepted point's (unscaled) Jacobian
                lam2, quit_seed = damp(lam2, accepted)
                if quit_seed:
                    break
                stop, last_check = paced_out(
                    it, max_iter, err, last_check, give_up, box_aim + stop_tol
                )
                if stop:
                    break
            best = keep_best(done, err, best, k, th, out_k, out_t, p)
            if done or best > next_seed_within:
                break  # the next seeds start close to this one: far off, they end far off too
        out_r[p] = best
        out_it[p] = iters


def position_ik(
    lengths,
    r_min,
    frame0: np.ndarray,
    targets,
    seeds_kappa,
    seeds_theta,
    *,
    eps: float = DEFAULT_EPSILON,
    stop_tol: float | None = None,
    max_iter: int = 40,
    box_half: float = 0.0,
    give_up: float = 0.7,
    next_seed_within: float = math.inf,
) -> IKSolution:
    """Configurations that bring the tip within eps of each target.

    lengths : (m, 3) cm; r_min : (m,) cm; frame0 : (4, 3) from kinematics.base_frame
    targets : (P, 3) cm; seeds_kappa, seeds_theta : (P, S, m) starting configurations
    eps : cm, success threshold; stop_tol : cm, where a seed stops (default eps / 20)
    box_half : cm, half the edge of each target's cube (0: point targets). Success is then
    the tip strictly inside the cube, or within eps of its centre.
    give_up : a seed stops early once give_up times its pace over the last 8 steps cannot
    close its gap in the steps left (0: run the full budget unless it stagnates).
    next_seed_within : cm; a target whose seeds so far all ended farther than this from its
    cube (or centre) tries no further seed.
    """
    c = IKCall.of(lengths, r_min, targets, seeds_kappa, seeds_theta, eps, stop_tol)
    out_r = np.full(c.n, np.inf)
    if c.n:
        _dls_batch(
            c.lengths,
            c.kmax,
            frame0,
            c.targets,
            c.seeds_kappa,
            c.seeds_theta,
            c.stop_tol,
            0.90 * box_half,
            0.98 * box_half,
            max_iter,
            c.kappa,
            c.theta,
            out_r,
            c.iterations,
            float(give_up),
            float(next_seed_within),
        )
    return IKSolution(*c.replayed(frame0, eps, box_half), c.iterations)


@dataclass
class IKCall:
    """An IK call's checked, contiguous inputs and the arrays its kernel writes: lengths
    (m, 3), targets (P, 3), seeds_kappa and seeds_theta (P, S, m), kmax (m,) = 1 / r_min,
    stop_tol; kappa, theta (P, m) signed (zero for a target no seed reached) and iterations
    (P,)."""

    lengths: np.ndarray
    targets: np.ndarray
    seeds_kappa: np.ndarray
    seeds_theta: np.ndarray
    kmax: np.ndarray
    stop_tol: float
    kappa: np.ndarray
    theta: np.ndarray
    iterations: np.ndarray

    @property
    def n(self) -> int:
        return int(self.targets.shape[0])

    @classmethod
    def of(cls, lengths, r_min, targets, seeds_kappa, seeds_theta, eps: float, stop_tol) -> IKCall:
        """ValueError on mismatched shapes; stop_tol None: eps / 20."""
        lengths = check_lengths(lengths)
        m = lengths.shape[0]
        targets = np.ascontiguousarray(targets, dtype=float).reshape(-1, 3)
        sk = np.ascontiguousarray(seeds_kappa, dtype=float)
        st = np.ascontiguousarray(seeds_theta, dtype=float)
        n = targets.shape[0]
        if sk.ndim != 3 or sk.shape[0] != n or sk.shape[2] != m or st.shape != sk.shape:
            raise ValueError(f"seeds must have shape ({n}, S, {m}), got {sk.shape} and {st.shape}")
        kmax = 1.0 / check_r_min(r_min, m)
        tol = eps / 20.0 if stop_tol is None else stop_tol
        out = np.zeros((n, m)), np.zeros((n, m)), np.zeros(n, dtype=np.int64)
        return cls(lengths, targets, sk, st, kmax, tol, *out)

    def replayed(
        self, frame0, eps: float, box_half: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(kappa, theta) canonical, and (tip, residual, success) of them (:func:`replayed`)."""
        kc, tc = canonical(self.kappa, self.theta)
        tip, residual, success = replayed(self.lengths, kc, tc, frame0, self.targets, eps, box_half)
        return kc, tc, tip, residual, success


def replayed(lengths, kappa, theta, frame0, targets, eps: float, box_half: float):
    """(tip (P, 3), residual (P,) cm to each target's centre, success (P,)) of IK answers
    replayed through forward itself, so that success means what it says: the tip within eps
    of the target, or strictly inside its cube (box_half > 0)."""
    if not len(targets):
        return np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=bool)
    tip = forward_from(lengths, kappa, theta, frame0)
    residual = np.linalg.norm(tip - targets, axis=1)
    success = residual <= eps
    if box_half > 0:
        success |= np.all(np.abs(tip - targets) < 0.99 * box_half, axis=1)
    return tip, residual, success
