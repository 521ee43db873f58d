"""Task constraints together: what a problem asks beyond the tip reaching each target, and the
exact replay every certificate passes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .approach import Approach
from .centerline import tip_tangents
from .obstacles import Obstacles


@dataclass(frozen=True, eq=False)
class TaskConstraints:
    """What a problem asks beyond the tip reaching each target (either part may be absent)."""

    approach: Approach | None = None
    obstacles: Obstacles | None = None

    @property
    def active(self) -> bool:
        return self.approach is not None or self.obstacles is not None

    def check(self, n_targets: int, base_position) -> None:
        """ValueError unless these constraints fit a workspace of n_targets and the base."""
        if self.approach is not None and self.approach.n_targets != n_targets:
            raise ValueError(
                f"the approach gives {self.approach.n_targets} directions for {n_targets} targets"
            )
        if self.obstacles is not None:
            try:
                self.obstacles.check_base(base_position)
            except ValueError as exc:  # named as a problem file names them
                raise ValueError(f"obstacles: {exc}") from exc

    def replay(
        self, lengths, kappa, theta, frame0: np.ndarray, targets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(ok, tangents) of certificates (N, m) for targets (N,): the exact approach and
        clearance checks (the tip criterion is the caller's)."""
        targets = np.asarray(targets, dtype=np.int64)
        tangents = tip_tangents(lengths, kappa, theta, frame0) if targets.size else np.zeros((0, 3))
        ok = np.ones(targets.size, dtype=bool)
        if self.approach is not None and targets.size:
            ok &= self.approach.ok(tangents, targets)
        if self.obstacles is not None and ok.any():
            idx = np.flatnonzero(ok)
            ok[idx] = self.obstacles.clear(lengths, kappa[idx], theta[idx], frame0)
        return ok, tangents

    def to_dict(self) -> dict:
        out: dict = {}
        if self.approach is not None:
            out["approach"] = self.approach.to_dict()
        if self.obstacles is not None:
            out.update(self.obstacles.to_dict())
        return out
