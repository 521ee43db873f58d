"""The robot's centre line as the clearance checks walk it (the sampled points, defined once for
the kernels and the replays) and its tip tangents (docs/METHOD.md, "Task constraints")."""

from __future__ import annotations

import numpy as np

from core.kinematics import (
    check_lengths,
)


def _piece_count(length: np.ndarray | float, spacing: float):
    """Arcs a piece of this length is cut into: ceil(length / spacing), 0 for no piece."""
    return np.where(np.asarray(length) > 0.0, np.ceil(np.asarray(length) / spacing), 0.0)


def centerline_points(
    lengths, kappa, theta, frame0: np.ndarray, spacing: float | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Plain-numpy walk of the chain: (points, tips, tangents) of N configurations.

    lengths : (m, 3) cm; kappa, theta : (N, m) (signed kappa allowed); frame0 : (4, 3)
    spacing : cm; None: no centre-line points (points is then (N, 0, 3))
    returns points (N, P, 3) cm, the robot's base point first and then every piece's points
    (see the module docstring); tips (N, 3) cm; tangents (N, 3) unit tip tangents.
    """
    lengths = check_lengths(lengths)
    kappa = np.atleast_2d(np.asarray(kappa, dtype=float))
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    n, m = kappa.shape
    if m != lengths.shape[0] or theta.shape != kappa.shape:
        raise ValueError(
            f"kappa and theta must have shape (N, {lengths.shape[0]}), got {kappa.shape} "
            f"and {theta.shape}"
        )
    r = np.broadcast_to(frame0[0], (n, 3)).copy()
    t = np.broadcast_to(frame0[1], (n, 3)).copy()
    u = np.broadcast_to(frame0[2], (n, 3)).copy()
    w = np.broadcast_to(frame0[3], (n, 3)).copy()
    pts: list[np.ndarray] = [r[:, None, :].copy()] if spacing is not None else []

    def arc(k: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # sin(k s)/k and (1 - cos(k s))/k with the straight limit, as kinematics.arc_terms
        phi = k * s
        small = np.abs(phi) < 1e-3
        safe = np.where(small, 1.0, k)
        p2 = phi * phi
        sk = np.where(small, s * (1 - p2 / 6 * (1 - p2 / 20)), np.sin(phi) / safe)
        ck = np.where(
            small, s * phi * (0.5 - p2 / 24 * (1 - p2 / 30)), 2 * np.sin(phi / 2) ** 2 / safe
        )
        return sk, ck

    for i in range(m):
        lb, ls, lt = lengths[i]
        ct = np.cos(theta[:, i])[:, None]
        st = np.sin(theta[:, i])[:, None]
        k = kappa[:, i][:, None]
        nrm = ct * u + st * w
        b = ct * w - st * u
        a = r + lb * t
        sk, ck = arc(k, np.full((n, 1), ls))
        e = a + sk * t + ck * nrm
        phi = k * ls
        t2 = np.cos(phi) * t + np.sin(phi) * nrm
        if spacing is not None:
            nb, ns, nt = (int(v) for v in _piece_count(np.array([lb, ls, lt]), spacing))
            if nb:
                sig = lb * np.arange(1, nb + 1) / nb
                pts.append(r[:, None, :] + sig[None, :, None] * t[:, None, :])
            if ns:
                sig = ls * np.arange(1, ns + 1) / ns
                ska, cka = arc(k, np.broadcast_to(sig, (n, ns)))
                pts.append(
                    a[:, None, :]
                    + ska[..., None] * t[:, None, :]
                    + cka[..., None] * nrm[:, None, :]
                )
            if nt:
                sig = lt * np.arange(1, nt + 1) / nt
                pts.append(e[:, None, :] + sig[None, :, None] * t2[:, None, :])
        r = e + lt * t2
        u = np.cos(phi) * nrm - np.sin(phi) * t
        w = b
        t = t2
    points = np.concatenate(pts, axis=1) if pts else np.zeros((n, 0, 3))
    return points, r, t


def tip_tangents(lengths, kappa, theta, frame0: np.ndarray) -> np.ndarray:
    """(N, 3) unit tip tangents of N configurations (the plain-numpy reference walk)."""
    return centerline_points(lengths, kappa, theta, frame0)[2]
