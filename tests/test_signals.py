"""engine_core.signals against closed forms: Eq. 18's instantaneous frequency, spectra, levels."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core import signals

T = np.arange(0, 20_000) * 1e-3  # 20 s at 1 kHz


@given(f1=st.floats(0.05, 2.0), f2=st.floats(3.0, 50.0), n=st.floats(4.0, 19.0))
@settings(max_examples=25, deadline=None)
def test_chirp_follows_eq18_and_sweeps_linearly(f1: float, f2: float, n: float) -> None:
    u = signals.chirp(T, 2.0, f1, f2, n, start_s=0.5)
    tau = T - 0.5
    inside = (tau >= 0) & (tau <= n)
    # Eq. 18 sample by sample (tolerance: float rounding of the phase, 1e-9 deg)
    expect = 2.0 * np.cos(2 * np.pi * f1 * tau + 2 * np.pi * (f2 - f1) * tau**2 / (2 * n))
    assert np.allclose(u[inside], expect[inside], atol=1e-9)
    assert np.all(u[~inside] == 0.0)
    # the phase derivative is the instantaneous frequency: f1 at the start, f2 at the end
    phase = np.unwrap(np.angle(np.exp(1j * (2 * np.pi * f1 * tau + np.pi * (f2 - f1) * tau**2 / n))))
    f_inst = np.gradient(phase, T) / (2 * np.pi)
    k0, k1 = np.flatnonzero(inside)[[5, -5]]
    assert f_inst[k0] == pytest.approx(f1, abs=0.02 + 0.01 * f2) and f_inst[k1] == pytest.approx(f2, rel=0.01)


def test_multisine_puts_its_power_on_its_tones_and_peaks_at_the_amplitude() -> None:
    u = signals.multisine(T, 1.5, 0.5, 20.0, 12, seed=3)
    assert np.max(np.abs(u)) == pytest.approx(1.5)
    spectrum = np.abs(np.fft.rfft(u)) ** 2
    freqs = np.fft.rfftfreq(len(u), 1e-3)
    in_band = (freqs >= 0.45) & (freqs <= 21.0)
    assert spectrum[in_band].sum() / spectrum.sum() > 0.95  # tolerance: leakage of tones not on the FFT grid
    assert not np.allclose(u, signals.multisine(T, 1.5, 0.5, 20.0, 12, seed=4))  # seeds realise other phases


def test_prbs_is_binary_and_holds_each_bit() -> None:
    u = signals.prbs(T, 0.8, 0.05, seed=1, start_s=1.0)
    assert set(np.unique(u[T >= 1.0])) == {-0.8, 0.8} and np.all(u[T < 1.0] == 0.0)
    changes = np.flatnonzero(np.diff(u[T >= 1.0]))
    assert np.all(np.diff(changes) % 50 == 0)  # switches only on the 50-sample bit grid


def test_steps_ramp_table_sine_levels() -> None:
    assert signals.steps(T, 5.0, [(4.0, 3.0), (1.0, 10.0)])[[0, 1500, 5000]].tolist() == [5.0, 10.0, 3.0]
    r = signals.ramp(T, 10.0, 70.0, 2.0, 12.0)
    assert (r[0], r[7000], r[-1]) == (10.0, pytest.approx(40.0), 70.0)
    tab = signals.table(T, [(10.0, 60.0), (0.0, 20.0)])
    assert tab[5000] == pytest.approx(40.0) and tab[-1] == 60.0
    s = signals.sine(T, 40.0, 10.0, 0.25, start_s=2.0)
    assert s[1000] == 40.0 and s[3000] == pytest.approx(50.0)  # a quarter period after the start
