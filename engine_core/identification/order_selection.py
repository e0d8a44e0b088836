"""Model order against fit % and an information criterion on the validation range."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from engine_core.identification.metrics import fit_percent

#: The suggested order is the smallest whose validation fit is within this of the best [%].
FIT_TOLERANCE_PERCENT = 0.5


@dataclass(frozen=True)
class OrderScore:
    """One candidate order: validation fit %, Akaike's criterion and FPE on the estimation data."""

    order: int
    n_parameters: int
    fit_percent_validation: float
    aic: float
    fpe: float


@dataclass(frozen=True)
class OrderSelection:
    """Scores of every candidate and the suggested order (see :data:`FIT_TOLERANCE_PERCENT`)."""

    scores: tuple[OrderScore, ...]
    suggested_order: int

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form with the selection rule."""
        return {
            "scores": [s.__dict__ for s in self.scores],
            "suggested_order": self.suggested_order,
            "rule": f"smallest order within {FIT_TOLERANCE_PERCENT:g} % of the best validation fit",
        }


def information_criteria(residual: np.ndarray, n_parameters: int) -> tuple[float, float]:
    """Akaike's AIC ``N ln(V) + 2 d`` and FPE ``V (1 + d/N) / (1 - d/N)``, ``V`` the mean squared residual.

    These are MATLAB's ``aic`` (raw) and ``fpe`` for a SISO model with ``d`` free parameters.
    """
    n = residual.size
    v = max(float(np.mean(residual**2)), 1e-300)
    ratio = min(n_parameters / n, 0.999)
    return n * float(np.log(v)) + 2.0 * n_parameters, v * (1.0 + ratio) / (1.0 - ratio)


def select_order(
    orders: range | list[int],
    fit: Callable[[int], tuple[np.ndarray, np.ndarray, int]],
    y_val: np.ndarray,
) -> OrderSelection:
    """Score each order; ``fit(n)`` returns (estimation residual, validation simulation, parameter count)."""
    scores = []
    for n in orders:
        residual, y_val_hat, d = fit(n)
        aic, fpe = information_criteria(residual, d)
        scores.append(OrderScore(n, d, fit_percent(y_val, y_val_hat), aic, fpe))
    finite = [s for s in scores if np.isfinite(s.fit_percent_validation)]
    best = max((s.fit_percent_validation for s in finite), default=float("nan"))
    suggested = next((s.order for s in finite if s.fit_percent_validation >= best - FIT_TOLERANCE_PERCENT), scores[0].order)
    return OrderSelection(tuple(scores), suggested)
