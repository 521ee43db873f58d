"""The GA baseline: truncation selection, bounded SBX crossover and polynomial mutation."""

from __future__ import annotations

from typing import Any, ClassVar, Unpack

import numpy as np

from .base import CommonSettings, Optimizer, _check_prob

# parents closer than this are not crossed (Deb's NSGA-II code uses the same EPS)
EPS = 1e-14


def sbx_children(
    y1: np.ndarray | float,
    y2: np.ndarray | float,
    lower: np.ndarray | float,
    upper: np.ndarray | float,
    eta: float,
    u: np.ndarray | float,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounded SBX (Deb & Agrawal 1995, as in NSGA-II's realcross) for given uniforms u.

    Elementwise: with a = min(y1, y2), b = max(y1, y2), for each side the spread factor is
    beta_q = (u alpha)^(1/(eta+1)) if u <= 1/alpha else (1 / (2 - u alpha))^(1/(eta+1)), where
    alpha = 2 - beta^-(eta+1), beta = 1 + 2 (a - lower) / (b - a) for the lower child c1 and
    beta = 1 + 2 (upper - b) / (b - a) for the upper child c2; c1 = (a + b - beta_q (b - a)) / 2,
    c2 = (a + b + beta_q (b - a)) / 2, both clipped to the bounds. Returns (c1, c2) with
    c1 <= c2; pairs with |y1 - y2| <= EPS are returned unchanged. With infinite bounds alpha = 2
    and this is the unbounded SBX, whose children are symmetric about (y1 + y2) / 2.
    """
    y1a, y2a, lo, hi, ua = np.broadcast_arrays(
        np.asarray(y1, dtype=float),
        np.asarray(y2, dtype=float),
        np.asarray(lower, dtype=float),
        np.asarray(upper, dtype=float),
        np.asarray(u, dtype=float),
    )
    a = np.minimum(y1a, y2a)
    b = np.maximum(y1a, y2a)
    cross = (b - a) > EPS
    d = np.where(cross, b - a, 1.0)  # a dummy width where not crossed avoids 0/0
    expo = 1.0 / (eta + 1.0)

    def beta_q(beta: np.ndarray) -> np.ndarray:
        alpha = 2.0 - beta ** -(eta + 1.0)
        ua_alpha = ua * alpha
        low_branch = ua <= 1.0 / alpha
        # the other branch's argument is evaluated too; keep it positive to avoid warnings
        first = np.where(low_branch, ua_alpha, 1.0) ** expo
        second = (1.0 / np.where(low_branch, 1.0, 2.0 - ua_alpha)) ** expo
        return np.where(low_branch, first, second)

    with np.errstate(over="ignore", divide="ignore"):
        bq1 = beta_q(1.0 + 2.0 * (a - lo) / d)
        bq2 = beta_q(1.0 + 2.0 * (hi - b) / d)
    c1 = np.clip(0.5 * ((a + b) - bq1 * d), lo, hi)
    c2 = np.clip(0.5 * ((a + b) + bq2 * d), lo, hi)
    return np.where(cross, c1, y1a), np.where(cross, c2, y2a)


def sbx(
    p1: np.ndarray,
    p2: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    eta: float,
    prob: float,
    var_prob: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """SBX of parent rows p1, p2 (pairs, n): each pair crosses with probability prob, then each
    variable with probability var_prob; the two children of a crossed variable are assigned to
    the two offspring in random order (as in NSGA-II's C code)."""
    pairs, n = p1.shape
    pair_cross = np.less_equal(rng.random(pairs), prob)
    var_cross = rng.random((pairs, n)) <= var_prob
    u = rng.random((pairs, n))
    swap = rng.random((pairs, n)) <= 0.5
    c_lo, c_hi = sbx_children(p1, p2, lower, upper, eta, u)
    child1 = np.where(swap, c_hi, c_lo)
    child2 = np.where(swap, c_lo, c_hi)
    do = pair_cross[:, None] & var_cross
    return np.where(do, child1, p1), np.where(do, child2, p2)


def polynomial_mutation_values(
    x: np.ndarray | float,
    lower: np.ndarray | float,
    upper: np.ndarray | float,
    eta: float,
    u: np.ndarray | float,
) -> np.ndarray:
    """Deb's bounded polynomial mutation (NSGA-II's real_mutate_ind) for given uniforms u.

    With d1 = (x - lower) / (upper - lower), d2 = (upper - x) / (upper - lower), p = 1/(eta+1):
    u <= 0.5: delta_q = (2u + (1 - 2u) (1 - d1)^(eta+1))^p - 1;
    u >  0.5: delta_q = 1 - (2(1 - u) + 2(u - 0.5) (1 - d2)^(eta+1))^p;
    x' = x + delta_q (upper - lower), clipped to the bounds. Variables with lower == upper stay.
    """
    xa, lo, hi, ua = np.broadcast_arrays(
        np.asarray(x, dtype=float),
        np.asarray(lower, dtype=float),
        np.asarray(upper, dtype=float),
        np.asarray(u, dtype=float),
    )
    width = hi - lo
    free = width > 0
    w = np.where(free, width, 1.0)  # a dummy width for fixed variables avoids 0/0
    d1 = (xa - lo) / w
    d2 = (hi - xa) / w
    p = 1.0 / (eta + 1.0)
    left = ua <= 0.5
    val_left = 2.0 * ua + (1.0 - 2.0 * ua) * (1.0 - d1) ** (eta + 1.0)
    val_right = 2.0 * (1.0 - ua) + 2.0 * (ua - 0.5) * (1.0 - d2) ** (eta + 1.0)
    delta_q = np.where(left, val_left**p - 1.0, 1.0 - val_right**p)
    y = np.clip(xa + delta_q * width, lo, hi)
    return np.where(free, y, xa)


def polynomial_mutation(
    X: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    eta: float,
    prob: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Mutate each variable of X (k, n) independently with probability prob."""
    mutate = rng.random(X.shape) <= prob
    u = rng.random(X.shape)
    return np.where(mutate, polynomial_mutation_values(X, lower, upper, eta, u), X)


class GA(Optimizer):
    """Real-coded GA baseline (paper, "Algorithms Compared"; docs/METHOD.md, "Optimisers").

    The paper reuses the operators of Bodily et al. 2017, which are not available; these are our
    defaults. Selection: truncation (0.5), the elite are the parents. Offspring: pairs of two
    distinct elite parents drawn uniformly at random (with replacement across pairs), bounded
    SBX (Deb & Agrawal; eta_c = 15, probability 0.9 per pair, 0.5 per variable; the paper's
    "crossover rate 0.9"), then Deb's bounded polynomial mutation (eta_m = 20, probability 0.1
    per variable; the paper's "mutation rate 0.1"). Each pair gives two children; children fill
    a full new population (no elitism, as for the EDA). All results lie within the bounds.
    """

    algorithm: ClassVar[str] = "ga"
    name = "ga"  # the instance name becomes "ga-select" with select=True

    def __init__(
        self,
        lower: Any,
        upper: Any,
        *,
        eta_c: float = 15.0,
        eta_m: float = 20.0,
        crossover_prob: float = 0.9,
        var_crossover_prob: float = 0.5,
        mutation_prob: float = 0.1,
        **common: Unpack[CommonSettings],
    ) -> None:
        super().__init__(lower, upper, **common)
        for label, eta in (("eta_c", eta_c), ("eta_m", eta_m)):
            if not (np.isfinite(eta) and eta >= 0):
                raise ValueError(f"{label} must be a non-negative number, got {eta!r}")
        self.eta_c = float(eta_c)
        self.eta_m = float(eta_m)
        self.crossover_prob = _check_prob("crossover_prob", crossover_prob)
        self.var_crossover_prob = _check_prob("var_crossover_prob", var_crossover_prob)
        self.mutation_prob = _check_prob("mutation_prob", mutation_prob)

    def _params(self) -> dict[str, Any]:
        return {
            "eta_c": self.eta_c,
            "eta_m": self.eta_m,
            "crossover_prob": self.crossover_prob,
            "var_crossover_prob": self.var_crossover_prob,
            "mutation_prob": self.mutation_prob,
        }

    def _fit(self, elite: np.ndarray) -> None:
        # the parents are the elite itself; nothing to estimate
        pass

    def _generate(self, rng: np.random.Generator, k: int) -> np.ndarray:
        assert self.elite is not None
        m = self.elite.shape[0]
        pairs = (k + 1) // 2
        i1 = rng.integers(0, m, pairs)
        if m > 1:
            # a second, different parent: draw from the m - 1 others
            i2 = rng.integers(0, m - 1, pairs)
            i2 = i2 + (i2 >= i1)
        else:
            i2 = i1
        c1, c2 = sbx(
            self.elite[i1],
            self.elite[i2],
            self.lower,
            self.upper,
            self.eta_c,
            self.crossover_prob,
            self.var_crossover_prob,
            rng,
        )
        children = np.stack([c1, c2], axis=1).reshape(2 * pairs, self.n)[:k]
        return polynomial_mutation(
            children, self.lower, self.upper, self.eta_m, self.mutation_prob, rng
        )
