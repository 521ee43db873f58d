"""Design problems: a robot spec with free and fixed lengths, a workspace and an objective."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.constraints import TaskConstraints
from core.ik import DEFAULT_EPSILON
from core.optim.base import penalty_fitness
from core.problem.objectives import DEFAULT_OBJECTIVE, objective_kind
from core.problem.robot import Robot
from core.reachability import (
    DEFAULT_ALPHA,
    DEFAULT_IK_BAND_LOW,
    MODES,
    PAPER_MODE,
    Reachability,
    estimate,
)
from core.workspace import Workspace

DEFAULT_SIGMA = 0.33  # objective units of penalty per percentage point below alpha


@dataclass
class Evaluation:
    """One design's evaluation. reachability is a fraction, alpha in the fitness is percent.

    estimated : reachability is extrapolated from IK on a sample of the misses, on a design
    certified to lie more than the mode's retry band below alpha (never a feasible one);
    reached then marks the certified targets only.
    """

    x: np.ndarray
    objective: float
    reachability: float
    reached: np.ndarray
    fitness: float
    feasible: bool
    mode: str
    seconds: float
    detail: Reachability | None = None
    torque: dict[str, Any] | None = None
    estimated: bool = False

    def to_dict(self, mask: bool = False) -> dict:
        d: dict[str, Any] = {
            "x": self.x.tolist(),
            "objective": self.objective,
            "reachability": self.reachability,
            "fitness": self.fitness,
            "feasible": self.feasible,
            "estimated": self.estimated,
            "mode": self.mode,
            "seconds": self.seconds,
        }
        if self.detail is not None:
            d["detail"] = self.detail.to_dict(mask=False)
        if self.torque is not None:
            d["torque"] = self.torque
        if mask:
            d["reached"] = self.reached.astype(int).tolist()
        return d


@dataclass
class Problem:
    """A design problem. alpha is the required reachability in percent (95 = 95 %), sigma the
    penalty per percentage point short of it, seed the common-random-number seed.
    default_design : (n_free,) cm, the design to evaluate when none is given (default: the
    middle of the bounds). constraints : approach directions and obstacles (docs/METHOD.md,
    "Task constraints"), or None. How a run searches (population, generations, ...) is not
    part of the problem: see core.run.Settings."""

    name: str
    robot: Robot
    workspace: Workspace
    objective: str = DEFAULT_OBJECTIVE
    alpha: float = DEFAULT_ALPHA
    sigma: float = DEFAULT_SIGMA
    seed: int = 0
    epsilon: float = DEFAULT_EPSILON
    ik_band_low: float = DEFAULT_IK_BAND_LOW
    default_design: tuple[float, ...] | None = None
    constraints: TaskConstraints | None = None

    def __post_init__(self) -> None:
        objective_kind(self.objective)  # validates the name
        if self.constraints is not None:
            self.constraints.check(self.workspace.n_targets, self.robot.base_position)
            if not self.constraints.active:
                self.constraints = None
        if not (0 < self.alpha <= 100):
            raise ValueError(f"alpha is a percentage in (0, 100], got {self.alpha}")
        if not (self.sigma >= 0 and np.isfinite(self.sigma)):
            raise ValueError(f"sigma must be a non-negative number, got {self.sigma}")
        if not (self.epsilon > 0 and np.isfinite(self.epsilon)):
            raise ValueError(f"epsilon must be a positive length (cm), got {self.epsilon}")
        if self.default_design is None:
            lo, hi = self.robot.bounds
            self.default_design = tuple(float(v) for v in (lo + hi) / 2)
        self.default_design = self.robot.check_design(self.default_design)

    @property
    def n_var(self) -> int:
        return len(self.robot.free)

    def penalty_fitness(self, objective: float, reachability: float) -> float:
        """f + sigma * max(0, alpha - Theta), alpha and Theta in percent (docs/METHOD.md)."""
        return float(penalty_fitness(objective, reachability, self.alpha, self.sigma))

    def is_feasible(self, n_reached: int) -> bool:
        # integer comparison: 100 * reached / K >= alpha without rounding trouble at 100 %
        return bool(100.0 * n_reached >= self.alpha * self.workspace.n_targets - 1e-9)

    def _torque_objective(
        self, lengths: np.ndarray, reach: Reachability
    ) -> tuple[float, np.ndarray, dict[str, Any]]:
        """Sum over targets of sum_i ||tau_i|| at each target's least-torque configuration.

        The torque IK is seeded with the reachability certificate (a configuration on the
        target) and the nearest samples of a fixed pool. A target only the position IK
        reached keeps its certificate's torque; one nobody reached is costed at the closest
        configuration found, so dropping a hard target cannot lower the objective. With task
        constraints every pose keeps them (core.reachability.constrained.keep_constraints).
        """
        from core.torque import default_seeds, min_torque_ik, tip_and_torques, torque_objective

        rb = self.robot
        frame0 = rb.frame0
        pts = self.workspace.points
        # 4 pool seeds beside the certificate: 8 cost 2.4x the time for the same optima
        seeds = default_seeds(lengths, rb.r_min, frame0, pts, n_seeds=4)
        cert = np.empty((len(pts), 1, seeds.shape[2]))
        ok = reach.reached
        cert[:, 0, 0::2] = np.where(ok[:, None], reach.kappa, seeds[:, 0, 0::2])
        cert[:, 0, 1::2] = np.where(ok[:, None], reach.theta, seeds[:, 0, 1::2])
        res = min_torque_ik(
            lengths,
            rb.r_min,
            frame0,
            pts,
            np.concatenate([cert, seeds], axis=1),
            payload=rb.payload,
            joint_masses=rb.masses,
            gravity=rb.gravity,
            eps=self.epsilon,
        )
        if self.constraints is not None:
            from core.reachability import keep_constraints

            res = keep_constraints(res, reach, lengths, rb, pts, self.constraints, self.epsilon)
        cost = res.cost.copy()
        only_pos = ok & ~res.success
        if only_pos.any():
            _, taus = tip_and_torques(
                lengths,
                reach.kappa[only_pos],
                reach.theta[only_pos],
                frame0,
                rb.payload,
                rb.masses,
                rb.gravity,
            )
            cost[only_pos] = torque_objective(taus)[1]
        reached = res.success | ok
        kap = np.where(res.success[:, None], res.kappa, reach.kappa)
        th = np.where(res.success[:, None], res.theta, reach.theta)
        detail = {
            "kappa": kap.tolist(),  # each target's least-torque configuration (NaN: none)
            "theta": th.tolist(),
            "cost": cost.tolist(),
            "torque_ik_seconds": res.seconds,
            "torque_ik_success": int(res.success.sum()),
        }
        return float(cost.sum()), reached, detail

    def evaluate(self, x, mode: str = PAPER_MODE) -> Evaluation:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float).reshape(-1)
        lengths = self.robot.lengths_of(x)
        frame0 = self.robot.frame0
        kw: dict[str, Any] = dict(
            mode=mode,
            seed=self.seed,
            alpha=self.alpha / 100.0,
            ik_band_low=self.ik_band_low / 100.0,
            eps=self.epsilon,
        )
        cheap = objective_kind(self.objective).vectorised
        if self.constraints is not None:
            from core.reachability import ConstrainedTask

            kw["task"] = ConstrainedTask(self.constraints, self.workspace)
        # the torque objective runs IK on every target anyway: its count stays exact
        reach = estimate(
            lengths,
            self.robot.r_min,
            frame0,
            self.workspace,
            **kw,
            allow_estimate=cheap is not None,
        )
        reached = reach.reached.copy()
        torque = None
        if cheap is not None:
            objective = float(cheap(x[None, :])[0])
        else:
            objective, reached, torque = self._torque_objective(lengths, reach)
        n_reached = int(reached.sum())
        fraction = n_reached / self.workspace.n_targets
        if reach.estimated:
            # certified below alpha - retry_band (so infeasible); the fraction extrapolated
            # from the misses IK tried orders such designs in the penalty
            fraction = reach.fraction
        return Evaluation(
            x=x,
            objective=objective,
            reachability=fraction,
            reached=reached,
            fitness=self.penalty_fitness(objective, fraction),
            feasible=self.is_feasible(n_reached),
            mode=mode,
            seconds=time.perf_counter() - t0,
            detail=reach,
            torque=torque,
            estimated=reach.estimated,
        )
