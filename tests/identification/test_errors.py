"""Bad data gets a typed error that names the problem."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.errors import ConfigError, DataError, SignalShapeError
from engine_core.identification import identify

RNG = np.random.default_rng(0)
U = RNG.standard_normal(2000)
Y = np.convolve(U, [0.0, 0.5, 0.3])[:2000]
METHODS = ["ss", "narx", "hw", "tf"]


@pytest.mark.parametrize("method", METHODS)
def test_length_mismatch(method: str) -> None:
    with pytest.raises(SignalShapeError, match=r"same length.*2000.*1999"):
        identify(method, u=U, y=Y[:-1], dt_s=0.01)  # type: ignore[arg-type]


@pytest.mark.parametrize("method", METHODS)
def test_nan_and_inf(method: str) -> None:
    y = Y.copy()
    y[7] = np.nan
    with pytest.raises(SignalShapeError, match=r"non-finite.*sample 7"):
        identify(method, u=U, y=y, dt_s=0.01)  # type: ignore[arg-type]
    u = U.copy()
    u[3] = np.inf
    with pytest.raises(SignalShapeError, match="non-finite"):
        identify(method, u=u, y=Y, dt_s=0.01)  # type: ignore[arg-type]


@pytest.mark.parametrize("method", METHODS)
def test_constant_input(method: str) -> None:
    with pytest.raises(DataError, match="constant"):
        identify(method, u=np.ones(2000), y=Y, dt_s=0.01)  # type: ignore[arg-type]


@pytest.mark.parametrize("method", METHODS)
def test_too_few_samples(method: str) -> None:
    with pytest.raises(DataError, match="too few samples"):
        identify(method, u=U[:30], y=Y[:30], dt_s=0.01)  # type: ignore[arg-type]


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan")])
def test_non_positive_dt(dt: float) -> None:
    with pytest.raises(ConfigError, match="dt_s"):
        identify("ss", u=U, y=Y, dt_s=dt)


def test_shape_message_quotes_shapes() -> None:
    with pytest.raises(SignalShapeError, match=r"\(n_samples,\).*\(2000, 2\)"):
        identify("ss", u=np.column_stack([U, U]), y=Y, dt_s=0.01)


def test_unknown_method_and_option() -> None:
    with pytest.raises(ConfigError, match="method"):
        identify("arx", u=U, y=Y, dt_s=0.01)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="unknown option"):
        identify("ss", u=U, y=Y, dt_s=0.01, n_poles=3)


def test_non_convergence_is_reported() -> None:
    model = identify("hw", u=U, y=Y + 0.1 * RNG.standard_normal(2000), dt_s=0.01, decimate_to_hz=None, max_nfev=2)
    assert model.report.converged is False
    assert any("did not converge" in w for w in model.report.warnings)
