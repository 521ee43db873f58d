"""The paper's EDA: a univariate normal model fitted to the truncation-selected elite."""

from __future__ import annotations

from typing import Any, ClassVar, Unpack

import numpy as np

from .base import CommonSettings, Optimizer


class EDA(Optimizer):
    """Univariate normal EDA (paper, "Optimization Using an EDA"; docs/METHOD.md, "Optimisers").

    After each tell the model is an independent normal per variable fitted to the elite (the
    top ``truncation`` share by fitness): ``mean_`` is the elite mean and ``std_`` the elite
    standard deviation with ddof=0 (the maximum-likelihood estimate, the usual UMDA_c choice;
    the paper does not say which). A new population is sampled from the model and clipped to the
    bounds. A zero standard deviation (e.g. a fixed variable, lower == upper) samples the mean.
    No variance floor or other tuning is added: the model may collapse, as the paper's does.
    """

    algorithm: ClassVar[str] = "eda"
    name = "eda"  # the instance name becomes "eda-select" with select=True

    def __init__(self, lower: Any, upper: Any, **common: Unpack[CommonSettings]) -> None:
        super().__init__(lower, upper, **common)
        self.mean_: np.ndarray | None = None
        self.std_: np.ndarray | None = None

    def _fit(self, elite: np.ndarray) -> None:
        self.mean_ = elite.mean(axis=0)
        self.std_ = elite.std(axis=0, ddof=0)

    def _generate(self, rng: np.random.Generator, k: int) -> np.ndarray:
        assert self.mean_ is not None and self.std_ is not None
        z = rng.standard_normal((k, self.n))
        return np.clip(self.mean_ + self.std_ * z, self.lower, self.upper)

    def _model_state(self) -> dict[str, Any] | None:
        if self.mean_ is None or self.std_ is None:
            return None
        return {"mean": self.mean_.tolist(), "std": self.std_.tolist()}
