"""The reference torque IK: scipy's trust-constr (the paper's solver) on the fast solver's problem.

Slow and thorough; tests and ``crdesign bench`` measure core.torque.solve against it.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import BFGS, Bounds, NonlinearConstraint, minimize

from core.kinematics import fk as kinematics
from core.torque import statics
from core.torque.solve import TorqueIKResult, prepare, result_from_q
from core.torque.statics import tip_torques_jac_kernel


def min_torque_ik_reference(
    lengths,
    r_min,
    frame0,
    targets,
    seeds=None,
    *,
    eps=1.0,
    max_iter=2000,
    tol=1e-6,
    gtol=1e-8,
    xtol=1e-10,
    hessian="2-point",
    scaled=True,
    **statics_args,
) -> TorqueIKResult:
    """Reference torque IK with scipy's trust-constr (the paper's solver); same I/O as
    :func:`min_torque_ik` (statics_args: its payload, joint_masses and gravity, which
    core.torque.solve.prepare takes).

    Per target and seed: minimise h(q) (analytic gradient) s.t. tip(q) = p (NonlinearConstraint
    with the analytic Jacobian from kinematics.tip_and_jacobian) and |kappa_i| <= 1/R_min,i
    (Bounds). hessian: "2-point" / "3-point" (finite differences of the analytic gradients) or
    "bfgs" (scipy's quasi-Newton default, several times more iterations). With scaled, the
    variables are (kappa_i l_s,i, theta_i), which cuts trust-constr's iterations about 3x.
    max_iter, gtol, xtol go to trust-constr. The best seed is the least h among those ending
    within tol (cm) of the target, else the least residual.
    """
    lengths, kmax, frame0, tg, sd, payload, masses, g = prepare(
        lengths, r_min, frame0, targets, seeds, **statics_args
    )
    m = lengths.shape[0]
    n = 2 * m
    ws = statics.scratch(m)
    tip = np.empty(3)
    jac = np.empty((3, n))
    tau = np.empty((m, 3))
    jtau = np.empty((3 * m, n))

    # optimise over x = q / d with d = (1/l_s, 1, ...): the bend angles kappa l_s and theta,
    # both in radians, so that trust regions and tolerances mean the same for all variables
    d = np.ones(n)
    if scaled:
        d[0::2] = np.where(lengths[:, 1] > 0, 1.0 / np.maximum(lengths[:, 1], 1e-300), 1.0)

    def fun(x):
        qx = np.ascontiguousarray(x * d)
        h = tip_torques_jac_kernel(
            lengths, qx[0::2], qx[1::2], frame0, masses, payload, g, ws, tip, jac, tau, jtau
        )
        return h, (jtau.T @ tau.reshape(-1)) * d

    def tip_of(x):
        qx = np.ascontiguousarray(x * d)
        out = np.empty(3)
        kinematics.tip_and_jacobian(lengths, qx[0::2], qx[1::2], frame0, out, np.empty((3, n)))
        return out

    def tip_jac(x):
        qx = np.ascontiguousarray(x * d)
        out = np.empty((3, n))
        kinematics.tip_and_jacobian(lengths, qx[0::2], qx[1::2], frame0, np.empty(3), out)
        return out * d

    if hessian not in ("2-point", "3-point", "bfgs"):
        raise ValueError(f"hessian must be '2-point', '3-point' or 'bfgs', got {hessian!r}")

    def hess():
        return BFGS() if hessian == "bfgs" else hessian

    lo = np.full(n, -np.inf)
    hi = np.full(n, np.inf)
    lo[0::2] = -kmax / d[0::2]
    hi[0::2] = kmax / d[0::2]
    bounds = Bounds(lo, hi)
    q = np.zeros((tg.shape[0], n))
    its = np.zeros(tg.shape[0], dtype=np.int64)
    t0 = time.perf_counter()
    for p in range(tg.shape[0]):
        con = NonlinearConstraint(tip_of, tg[p], tg[p], jac=tip_jac, hess=hess())
        best = (True, np.inf, np.inf)
        for s in range(sd.shape[1]):
            x0 = sd[p, s] / d
            x0[0::2] = np.clip(x0[0::2], lo[0::2], hi[0::2])
            out = minimize(
                fun,
                x0,
                jac=True,
                hess=hess(),
                method="trust-constr",
                constraints=[con],
                bounds=bounds,
                options={"maxiter": int(max_iter), "gtol": gtol, "xtol": xtol},
            )
            x = out.x.copy()
            x[0::2] = np.clip(x[0::2], lo[0::2], hi[0::2])
            its[p] += out.nit
            res = float(np.linalg.norm(tip_of(x) - tg[p]))
            h = float(fun(x)[0])
            key = (res > tol, h if res <= tol else np.inf, res)
            if key < best:
                best = key
                q[p] = x * d
    seconds = time.perf_counter() - t0
    return result_from_q(lengths, frame0, tg, q, payload, masses, g, eps, its, seconds)
