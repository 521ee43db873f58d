"""Motor sizing: the torque each joint's actuator must deliver for a design (N m)."""

from __future__ import annotations

from typing import Any

import numpy as np

from core.problem import Evaluation, Problem
from core.torque.statics import CM_TO_M, tip_and_torques


def worst_case_torques(lengths, masses, payload: float, gravity) -> np.ndarray:
    """(m,) N m: each joint's largest torque magnitude over all configurations.

    lengths : (m, 3) cm; masses : (m,) kg; payload : kg; gravity : (3,) m/s^2.
    Joint i's torque is 0.01 |sum over the masses distal to its base of m (c - r_b,i) x g|;
    each term is at most m |g| |c - r_b,i|, and |c - r_b,i| is at most the arc length from
    r_b,i to c (the centroid of a curve lies no farther than its mean point distance). So
    tau_i <= 0.01 |g| (m_p L_i + sum_{j>=i} m_j (L_i - L_j + l_j / 2)), with L_i the length
    from joint i's base to the tip and l_j joint j's length: the closed form of the chain
    from joint i out held straight and horizontal, which attains it. Whether the joints
    before i can point that chain horizontally depends on the base pose and their bend
    limits; the bound holds either way, so it is a safe rating.
    """
    lengths = np.asarray(lengths, dtype=float)
    l_joint = lengths.sum(axis=1)
    masses = np.asarray(masses, dtype=float)
    g = float(np.linalg.norm(gravity))
    # to_tip[i]: from joint i's base to the tip
    to_tip = np.cumsum(l_joint[::-1])[::-1]
    out = np.empty(len(l_joint))
    for i in range(len(l_joint)):
        arms = to_tip[i] - to_tip[i:] + 0.5 * l_joint[i:]
        out[i] = CM_TO_M * g * (payload * to_tip[i] + float(np.dot(masses[i:], arms)))
    return out


def _peaks(ids: np.ndarray, mags: np.ndarray) -> tuple[list[float | None], list[int | None]]:
    """Per joint: the largest magnitude over the rows and the target id where it peaks."""
    if not len(ids):
        return [None] * mags.shape[1], [None] * mags.shape[1]
    at = np.argmax(mags, axis=0)
    return mags[at, np.arange(mags.shape[1])].tolist(), ids[at].astype(int).tolist()


def motor_sizing(problem: Problem, ev: Evaluation) -> dict[str, Any]:
    """What each joint's actuator must hold for design ev (N m), as JSON.

    certified : the peak |tau_i| over the reached targets at the configurations reachability
    certified (ev.detail), with the target where it peaks; least_torque (torque objectives
    only) : the same at the torque-minimising configurations the objective uses, with each
    target's total sum_i |tau_i| (the objective's per-target cost); worst_case : the bound
    over every configuration (:func:`worst_case_torques`); rating : the larger of the peaks
    the run's configurations need, per joint.
    """
    rb = problem.robot
    lengths = rb.lengths_of(ev.x)
    frame0 = rb.frame0
    m = rb.m

    def at(kap: np.ndarray, th: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ids = np.flatnonzero(mask & np.all(np.isfinite(kap), axis=1))
        if not ids.size:
            return ids, np.zeros((0, m))
        _, taus = tip_and_torques(
            lengths, kap[ids], th[ids], frame0, rb.payload, rb.masses, rb.gravity
        )
        return ids, np.linalg.norm(taus, axis=-1)

    out: dict[str, Any] = {
        "unit": "N m",
        "joints": [f"joint {i + 1}" for i in range(m)],
        "payload": rb.payload,
        "joint_masses": rb.masses.tolist(),
        "gravity": list(rb.gravity),
        "worst_case": worst_case_torques(lengths, rb.masses, rb.payload, rb.gravity).tolist(),
    }
    peaks: list[list[float | None]] = []
    if ev.detail is not None:
        ids, mags = at(ev.detail.kappa, ev.detail.theta, ev.detail.reached)
        peak, where = _peaks(ids, mags)
        out["certified"] = {"peak": peak, "target": where, "n_targets": int(ids.size)}
        peaks.append(peak)
    if ev.torque is not None:
        kap = np.array(ev.torque["kappa"], dtype=float)
        th = np.array(ev.torque["theta"], dtype=float)
        ids, mags = at(kap, th, ev.reached)
        peak, where = _peaks(ids, mags)
        out["least_torque"] = {
            "peak": peak,
            "target": where,
            "n_targets": int(ids.size),
            "targets": ids.tolist(),
            # sum_i |tau_i| per reached target: the objective's cost of that target
            "total": mags.sum(axis=1).tolist(),
            "objective": ev.objective,
        }
        peaks.append(peak)
    rating: list[float | None] = []
    for i in range(m):
        vals = [float(v) for p in peaks if (v := p[i]) is not None]
        rating.append(max(vals) if vals else None)
    out["rating"] = rating
    return out


def sizing_lines(sizing: dict[str, Any]) -> list[str]:
    """The motor sizing as the CLI summary prints it, one line per joint."""
    lines = ["motor sizing (peak |torque| over the reached targets; worst case: any pose):"]
    cert = sizing.get("certified") or {}
    least = sizing.get("least_torque") or {}
    for i, name in enumerate(sizing["joints"]):
        parts = []
        for label, block in (("certified", cert), ("least-torque", least)):
            if block and block["peak"][i] is not None:
                parts.append(f"{label} {block['peak'][i]:.3f} N m at target {block['target'][i]}")
        parts.append(f"worst case {sizing['worst_case'][i]:.3f} N m")
        lines.append(f"  {name:<8} " + ", ".join(parts))
    return lines
