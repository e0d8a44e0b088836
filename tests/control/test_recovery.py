"""The robust recovery time (defect 8) on constructed signals: the oracle is the construction."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core.control.cruise_metrics import MIN_DWELL_S, load_settled_s, recovery

time_s = np.arange(20_000) * 1e-3  # 20 s at 1 kHz


def _decay(t0: float, peak: float, tau: float) -> np.ndarray:
    """An error that jumps to ``peak`` at ``t0`` and decays with ``tau``: leaves a 5 rpm band at t0 + tau ln(peak/5)."""
    e = np.zeros_like(time_s)
    m = time_s >= t0
    e[m] = peak * np.exp(-(time_s[m] - t0) / tau)
    return e


def test_exponential_recovery_matches_the_closed_form() -> None:
    e = _decay(2.0, 20.0, 0.5)
    rec = recovery(time_s, e, 5.0, load_settled_s=2.0)
    assert rec.recovered
    assert abs(rec.recovery_time_s - 0.5 * np.log(20.0 / 5.0)) <= 2e-3  # two samples


def test_noise_spikes_shorter_than_the_dwell_do_not_count() -> None:
    e = _decay(2.0, 20.0, 0.5)
    spikes = e.copy()
    for t in (5.0, 9.0, 17.3):  # single-sample spikes long after the recovery
        spikes[int(t * 1000)] = 6.0
    assert abs(recovery(time_s, spikes, 5.0, 2.0).recovery_time_s - recovery(time_s, e, 5.0, 2.0).recovery_time_s) < 1e-12


def test_chatter_at_the_band_edge_is_one_excursion() -> None:
    e = np.where(
        (time_s > 3.0) & (time_s < 4.0), 5.2 * np.sign(np.sin(2 * np.pi * 100 * time_s)).clip(0, 1), 0.0
    )  # 5 ms on/off for 1 s
    rec = recovery(time_s, e, 5.0, 2.0)
    assert abs(rec.recovery_time_s - 2.0) <= 0.01  # the chattering second ends at 4 s, 2 s after the load settled


def test_the_clock_starts_when_the_load_stops_changing() -> None:
    e = _decay(2.0, 20.0, 0.5)  # back in band at 2.69 s, while a ramp runs to 12 s
    assert recovery(time_s, e, 5.0, load_settled_s=12.0).recovery_time_s == 0.0
    load = np.clip((time_s - 2.0) / 10.0, 0.0, 1.0) * 60.0 + 10.0
    assert abs(load_settled_s(time_s, load) - 12.0) <= 1e-3


def test_a_run_that_ends_outside_the_band_has_not_recovered() -> None:
    e = np.where(time_s > 15.0, 8.0, 0.0)
    assert not recovery(time_s, e, 5.0, 2.0).recovered


@settings(max_examples=60, deadline=None)
@given(peak=st.floats(4.9, 5.1), width_s=st.floats(0.0, 0.2))
def test_nearly_identical_runs_get_nearly_identical_recovery_times(peak: float, width_s: float) -> None:
    """The issue's case: a speed that peaks at the band's edge near the end of a ramp.

    A bump of ``peak`` rpm lasting ``width_s`` at 12 s (the ramp's end) changes the recovery
    time by at most its own length plus the dwell, never by the ramp's 10 s.
    """
    e = _decay(2.0, 20.0, 0.1)
    e[(time_s >= 12.0) & (time_s < 12.0 + width_s)] = peak
    rec = recovery(time_s, e, 5.0, load_settled_s=12.0)
    assert rec.recovered and 0.0 <= rec.recovery_time_s <= width_s + MIN_DWELL_S + 1e-3


def test_a_train_of_noise_spikes_is_no_excursion() -> None:
    """Found in review: 1 ms spikes every 30 ms for 2 s (3 % of the samples outside, every gap shorter than the
    dwell) were merged into one 2 s excursion and moved the recovery from 1.39 s to 9.98 s."""
    e = _decay(2.0, 20.0, 0.5)
    spiky = e.copy()
    spiky[np.arange(10_000, 12_000, 30)] = 6.0  # 10 s to 12 s
    base = recovery(time_s, e, 5.0, 2.0).recovery_time_s
    assert abs(base - 0.5 * np.log(4.0)) <= 2e-3
    assert recovery(time_s, spiky, 5.0, 2.0).recovery_time_s == base
    # the same stretch really outside for a third of its time (10 ms in every 30) is an excursion ending at 12 s
    held = e.copy()
    for k in range(10_000, 12_000, 30):
        held[k : k + 10] = 6.0
    assert abs(recovery(time_s, held, 5.0, 2.0).recovery_time_s - 10.0) <= 0.03


def test_a_run_that_ends_before_the_load_settles_has_not_recovered() -> None:
    """Found in review: a 10 s run of the 2-12 s ramp reported recovered with recovery time 0 (the load's last change
    was its last sample)."""
    load = np.clip((time_s - 2.0) / 10.0, 0.0, 1.0) * 60.0 + 10.0
    short = time_s < 10.0
    settled = load_settled_s(time_s[short], load[short])
    assert settled == pytest.approx(time_s[short][-1])
    assert not recovery(time_s[short], np.zeros(short.sum()), 5.0, settled).recovered
