"""Helpers only the core tests use: single-purpose wrappers over the engine's kernels that
the product itself does not need."""

from __future__ import annotations

import numpy as np

from core.kinematics import base_frame, check_lengths, forward
from core.reachability import ConstrainedTask, Reachability, estimate
from core.torque.statics import (
    DEFAULT_GRAVITY,
    check_frame,
    check_gravity,
    check_masses,
    check_payload,
    scratch,
    tip_and_torques,
    tip_torques_jac_kernel,
)

# the three-joint arm of the constraint tests, its base at the origin along +y
CONSTRAINT_LENGTHS = np.array([[10.0, 25.0, 0.0], [10.0, 20.0, 0.0], [10.0, 20.0, 45.0]])
CONSTRAINT_FRAME = base_frame([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])


def box_at(lo, hi):
    """An axis-aligned box mesh from corner lo to corner hi."""
    import trimesh

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    mesh = trimesh.creation.box(extents=hi - lo)
    mesh.apply_translation((lo + hi) / 2)
    return mesh


def tips_of(lengths, k, t, frame=CONSTRAINT_FRAME):
    """Tips (N, 3) of configurations k, t on the base frame (4, 3)."""
    return forward(
        lengths=lengths,
        kappa=k,
        theta=t,
        base_position=frame[0],
        base_tangent=frame[1],
        base_normal=frame[2],
    )


def estimate_constrained(lengths, r_min, frame0, ws, constraints, **kw) -> Reachability:
    """core.reachability.estimate (same keyword arguments) under these task constraints."""
    return estimate(lengths, r_min, frame0, ws, task=ConstrainedTask(constraints, ws), **kw)


def joint_torques(
    lengths, kappa, theta, frame0, payload=1.0, joint_masses=1.0, gravity=DEFAULT_GRAVITY
) -> np.ndarray:
    """Joint torques (N, m, 3) N m (or (m, 3) for one (m,) config); see :func:`tip_and_torques`."""
    return tip_and_torques(lengths, kappa, theta, frame0, payload, joint_masses, gravity)[1]


def torque_jacobian(
    lengths, kappa, theta, frame0, payload=1.0, joint_masses=1.0, gravity=DEFAULT_GRAVITY
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One configuration's tip (3,), tip Jacobian (3, 2m), torques (m, 3), dtau/dq (3m, 2m).

    q = (kappa_1, theta_1, ..., kappa_m, theta_m); kappa, theta are (m,).
    """
    lengths = check_lengths(lengths)
    m = lengths.shape[0]
    frame0 = check_frame(frame0)
    k = np.ascontiguousarray(kappa, dtype=float)
    th = np.ascontiguousarray(theta, dtype=float)
    if k.shape != (m,) or th.shape != (m,):
        raise ValueError(f"kappa and theta must have shape ({m},) for one configuration")
    tip = np.empty(3)
    jac = np.empty((3, 2 * m))
    tau = np.empty((m, 3))
    jtau = np.empty((3 * m, 2 * m))
    tip_torques_jac_kernel(
        lengths,
        k,
        th,
        frame0,
        check_masses(joint_masses, m),
        check_payload(payload),
        check_gravity(gravity),
        scratch(m),
        tip,
        jac,
        tau,
        jtau,
    )
    return tip, jac, tau, jtau
