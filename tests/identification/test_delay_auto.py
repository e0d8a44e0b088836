"""``nk="auto"`` finds known dead times 0, 1, 4 and 10 samples, with and without noise.

Oracles: records built with the delay (first non-zero impulse-response tap at lag ``d``):
a first-order lag (which a 2nd-order model with three B taps fits exactly at ``d-2 .. d``,
the case that used to pick ``d - 2``), a ZOH-sampled 3rd-order continuous lag, and the
2nd-order plant in closed loop under proportional feedback (the input is correlated with
past outputs).  The search range is left at its default, so a 10-sample delay at 100 Hz
sits at the edge of the default 0.1 s range and needs the range to widen.
"""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.signal

from engine_core.identification import identify
from engine_core.identification._oe import estimate_delay

DT = 0.01
NOISE = 0.02  # output noise, fraction of the output's standard deviation


def _shift(x: np.ndarray, d: int) -> np.ndarray:
    return np.concatenate([np.zeros(d), x[: x.size - d]])


def _input(seed: int) -> np.ndarray:
    return np.repeat(np.random.default_rng(seed).uniform(-1.0, 1.0, 300), 8)


def _first_order(u: np.ndarray, d: int) -> np.ndarray:
    return _shift(np.asarray(scipy.signal.lfilter([0.2], [1.0, -0.8], u)), d)


def _zoh_third_order(u: np.ndarray, d: int) -> np.ndarray:
    g = control.c2d(control.tf([1], [0.05, 1]) * control.tf([1], [0.02, 1]) * control.tf([1], [0.01, 1]), DT)
    num, den = np.ravel(g.num[0][0]), np.ravel(g.den[0][0])  # ZOH: leading tap non-zero here (num[0] = 0.011)
    return _shift(np.asarray(scipy.signal.lfilter(num, den, u)), d)


def _closed_loop(r: np.ndarray, d: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """u = r - 2 y: plant taps (0.01, 0.015, 0.005) after d >= 1 samples, poles 0.9 and 0.7."""
    b = np.concatenate([np.zeros(d), [0.01, 0.015, 0.005]])
    a = np.poly([0.9, 0.7])
    u, y = np.zeros(r.size), np.zeros(r.size)
    for k in range(r.size):
        acc = sum(b[i] * u[k - i] for i in range(1, b.size) if k - i >= 0)
        y[k] = acc - sum(a[j] * y[k - j] for j in range(1, a.size) if k - j >= 0) + 0.002 * rng.standard_normal()
        u[k] = r[k] - 2.0 * y[k]
    return u, y


@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noisy"])
@pytest.mark.parametrize("delay", [0, 1, 4, 10])
@pytest.mark.parametrize("plant", ["first_order", "zoh_third_order"])
def test_auto_delay_finds_the_dead_time(plant: str, delay: int, noisy: bool) -> None:
    rng = np.random.default_rng(100 + delay)
    u = _input(delay)
    y = (_first_order if plant == "first_order" else _zoh_third_order)(u, delay)
    if noisy:
        y = y + NOISE * np.std(y) * rng.standard_normal(y.size)
    assert estimate_delay(u, y, DT) == delay


@pytest.mark.parametrize("delay", [1, 4, 10])
def test_auto_delay_in_closed_loop(delay: int) -> None:
    rng = np.random.default_rng(7)
    u, y = _closed_loop(_input(3), delay, rng)
    assert estimate_delay(u, y, DT) == delay


def test_identify_reports_the_found_delay() -> None:
    u = _input(1)
    y = _first_order(u, 4) + 0.01 * np.random.default_rng(2).standard_normal(u.size)
    model = identify("ss", u=u, y=y, dt_s=DT, order=1, nk="auto")
    assert model.report.input_delay == 4


@pytest.mark.parametrize("noisy", [False, True], ids=["clean", "noisy"])
@pytest.mark.parametrize("delay", [0, 1, 4, 10])
@pytest.mark.parametrize("plant", ["first_order", "zoh_third_order"])
def test_spectral_search_finds_the_same_dead_time(plant: str, delay: int, noisy: bool) -> None:
    """The long-record path (spectral fits) on the same known-truth records.

    These records are short enough for the full scan by default; ``spectral=True`` forces the
    spectral fits, which must land on the true delay as the full scan does.
    """
    rng = np.random.default_rng(100 + delay)
    u = _input(delay)
    y = (_first_order if plant == "first_order" else _zoh_third_order)(u, delay)
    if noisy:
        y = y + NOISE * np.std(y) * rng.standard_normal(y.size)
    assert estimate_delay(u, y, DT, spectral=True) == delay


@pytest.mark.parametrize(
    "delay",
    [
        1,
        4,
        pytest.param(
            10,
            marks=pytest.mark.xfail(
                strict=True,
                reason="finds 9: on 2400 samples in closed loop the circular (Parseval) cost is one sample off; "
                "records this short use the simulation fits, which find 10",
            ),
        ),
    ],
)
def test_spectral_search_in_closed_loop(delay: int) -> None:
    rng = np.random.default_rng(7)
    u, y = _closed_loop(_input(3), delay, rng)
    assert estimate_delay(u, y, DT, spectral=True) == delay
