"""Fit %, NRMSE, RMSE and residual tests against hand computations and invariants."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from engine_core.errors import SignalShapeError
from engine_core.identification import (
    correlation_band,
    fit_percent,
    input_residual_crosscorrelation,
    nrmse,
    residual_autocorrelation,
    rmse,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)


def test_fit_percent_hand_computation() -> None:
    y = np.array([1.0, 2.0, 3.0, 4.0])
    y_hat = np.array([1.0, 2.0, 3.0, 5.0])
    # ||y - y_hat|| = 1, ||y - mean|| = sqrt(1.5^2 + 0.5^2 + 0.5^2 + 1.5^2) = sqrt(5)
    assert fit_percent(y, y_hat) == pytest.approx(100 * (1 - 1 / np.sqrt(5)), rel=1e-12)
    assert rmse(y, y_hat) == pytest.approx(0.5, rel=1e-12)  # sqrt(1/4)
    assert nrmse(y, np.full(4, 2.5)) == pytest.approx(1.0, rel=1e-12)  # the mean: fit 0 %


@settings(max_examples=50, deadline=None)
@given(arrays(float, st.integers(3, 50), elements=finite))
def test_fit_of_itself_is_100(y: np.ndarray) -> None:
    assert fit_percent(y, y) == 100.0


@settings(max_examples=50, deadline=None)
@given(
    arrays(float, 20, elements=st.floats(-10, 10)),
    arrays(float, 20, elements=st.floats(-10, 10)),
    st.floats(0.1, 100.0),
    st.floats(-100.0, 100.0),
)
def test_fit_invariant_to_offset_and_scale(y: np.ndarray, e: np.ndarray, scale: float, offset: float) -> None:
    if np.std(y) < 1e-3:
        return
    y_hat = y + 0.1 * e
    # Affine change of units of both signals leaves fit % unchanged (to rounding, 1e-6 %).
    assert fit_percent(scale * y + offset, scale * y_hat + offset) == pytest.approx(fit_percent(y, y_hat), abs=1e-6)


def test_white_residuals_inside_band() -> None:
    rng = np.random.default_rng(3)
    e = rng.standard_normal(20000)
    u = rng.standard_normal(20000)
    band = correlation_band(e.size)
    assert band == pytest.approx(2.576 / np.sqrt(20000))
    auto = residual_autocorrelation(e)
    assert auto[0] == pytest.approx(1.0)
    assert auto.shape == (26,)
    # 99 % band: with 25 lags a few excursions are possible, allow up to 2.
    assert np.count_nonzero(np.abs(auto[1:]) > band) <= 2
    assert np.count_nonzero(np.abs(input_residual_crosscorrelation(u, e)) > band) <= 2
    # A residual that is a delayed copy of the input is caught at lag 3.
    assert input_residual_crosscorrelation(u, np.concatenate([np.zeros(3), u[:-3]]))[3] > 0.99


def test_length_mismatch() -> None:
    with pytest.raises(SignalShapeError, match="same length"):
        fit_percent(np.zeros(3), np.zeros(4))
