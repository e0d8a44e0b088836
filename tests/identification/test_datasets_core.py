"""engine_core.datasets: the table checks (property-based), Eq. 17 from speed and dyno torque
against the simulator's true engine torque, and the preprocessing record."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from engine_core.config import parse_run_config
from engine_core.datasets.mapping import BenchParameters, ChannelMapping
from engine_core.datasets.preprocess import prepare_dataset, reconstruct_eq17
from engine_core.datasets.spec import Preprocessing
from engine_core.datasets.table import check_table
from engine_core.errors import DatasetError
from engine_core.simulation import simulate_bench


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(10, 400),
    dt=st.floats(1e-4, 1.0),
    t0=st.floats(-100, 100),
    where=st.floats(0.05, 0.95),
    gap=st.integers(2, 50),
    kind=st.sampled_from(["ok", "gap", "back", "nan"]),
)
def test_check_table_finds_the_defect_where_it_is(n: int, dt: float, t0: float, where: float, gap: int, kind: str) -> None:
    t = t0 + np.arange(n) * dt
    x = np.sin(np.arange(n) / 5.0)
    k = max(1, min(n - 2, int(where * n)))
    if kind == "ok":
        assert check_table(t, {"x": x}) == pytest.approx(dt, rel=1e-6)
        return
    if kind == "gap":
        t = np.r_[t[:k], t[k:] + (gap - 1) * dt]
        msg = f"row {k - 1})"
    elif kind == "back":
        t = t.copy()
        t[k] = t[k - 1]
        msg = f"row {k} "
    else:
        x = x.copy()
        x[k] = np.nan
        msg = f"first at row {k} "
    with pytest.raises(DatasetError) as exc:
        check_table(t, {"x": x})
    assert msg in exc.value.message and exc.value.field == ("x" if kind == "nan" else "time_s")


def test_eq17_from_speed_and_dyno_torque_matches_the_true_engine_torque() -> None:
    """Oracle: the simulator's engine torque through the same G_filter; the bench's own Table 3
    shaft.  The encoder speed has no noise here, so the only error is the ZOH-vs-Tustin mismatch of
    the discretised derivative: within 1 % of the torque swing (measured 0.3 %)."""
    cfg = parse_run_config(
        {
            "kind": "bench",
            "duration_s": 8,
            "throttle": {
                "type": "chirp",
                "offset_deg": 5,
                "amplitude_deg": 1,
                "start_hz": 0.2,
                "end_hz": 5,
                "duration_s": 6,
                "start_s": 1,
            },
        }
    )
    res = simulate_bench(cfg)
    c = res.channels
    mapping = ChannelMapping(
        input="throttle_command_deg",
        output_mode="eq17",
        speed="speed_rpm",
        dyno_torque="dyno_torque_nm",
        bench=BenchParameters(filter_order=2, filter_cutoff_hz=15.0),
    )
    rebuilt = reconstruct_eq17(c["speed_rpm"], c["dyno_torque_nm"], 1e-3, mapping)
    b, a = scipy.signal.butter(2, 2 * np.pi * 15.0, analog=True)
    bd, ad = scipy.signal.bilinear(b, a, fs=1000.0)
    truth = scipy.signal.lfilter(bd, ad, c["engine_torque_nm"], zi=scipy.signal.lfilter_zi(bd, ad) * c["engine_torque_nm"][0])[0]
    swing = np.ptp(truth[1000:])
    assert np.max(np.abs(rebuilt[1000:] - truth[1000:])) < 0.01 * swing


def test_preprocessing_records_every_step_and_the_rate_change() -> None:
    t = np.arange(5000) * 1e-3
    rng = np.random.default_rng(0)
    u = np.repeat(rng.uniform(-1, 1, 50), 100)
    y = scipy.signal.lfilter([0.05], [1, -0.95], u) + 0.1 * t  # a drift
    mapping = ChannelMapping(input="u", output="y")
    native = prepare_dataset(t, {"u": u, "y": y}, mapping, Preprocessing())
    assert native.dt_s == pytest.approx(1e-3) and native.rate_change is None and native.steps[-1] == "native rate kept: 1000 Hz"
    pre = Preprocessing(detrend="linear", resample_to_hz=200, filter={"type": "lowpass", "high_hz": 50})
    p = prepare_dataset(t, {"u": u, "y": y}, mapping, pre)
    assert p.dt_s == pytest.approx(5e-3) and p.rate_change is not None and "1000 Hz to 200 Hz" in p.rate_change
    assert any("linear trends removed" in s for s in p.steps) and any("low pass at 50 Hz" in s for s in p.steps)
    assert abs(np.polyfit(np.arange(p.y.size), p.y, 1)[0]) < 1e-6  # the drift is gone
    with pytest.raises(DatasetError) as exc:
        prepare_dataset(t, {"u": u, "y": y}, mapping, Preprocessing(filter={"type": "lowpass", "high_hz": 600}))
    assert exc.value.field == "preprocessing.filter.high_hz" and "Nyquist frequency 500 Hz" in exc.value.message
    with pytest.raises(DatasetError) as exc:
        prepare_dataset(t, {"u": u, "y": y}, mapping, Preprocessing(estimation_range={"start_s": 7, "end_s": 9}))
    assert exc.value.field == "preprocessing.estimation_range" and "spans 0 to 4.999 s" in exc.value.message


def test_a_validation_range_beyond_the_record_is_refused_not_clipped() -> None:
    """Record 0..4.999 s: a validation range ending at 6 s used to be cut to the record silently."""
    t = np.arange(5000) * 1e-3
    u = np.repeat(np.random.default_rng(1).uniform(-1, 1, 50), 100)
    channels = {"u": u, "y": scipy.signal.lfilter([0.05], [1, -0.95], u)}
    mapping = ChannelMapping(input="u", output="y")
    pre = Preprocessing(estimation_range={"start_s": 0, "end_s": 3}, validation_range={"start_s": 3, "end_s": 6})
    with pytest.raises(DatasetError) as exc:
        prepare_dataset(t, channels, mapping, pre)
    assert exc.value.field == "preprocessing.validation_range"
    assert "end_s = 6 s" in exc.value.message and "spans 0 to 4.999 s" in exc.value.message
    # half a sample beyond the last sample still names it (the nearest sample is the record's end)
    ok = Preprocessing(estimation_range={"start_s": 0, "end_s": 3}, validation_range={"start_s": 3, "end_s": 4.9994})
    assert prepare_dataset(t, channels, mapping, ok).u_val.size > 1999
    # the record's duration (5000 samples of 1 ms: 5 s) is a valid end, as the Datasets page offers it
    whole = Preprocessing(estimation_range={"start_s": 0, "end_s": 3}, validation_range={"start_s": 3, "end_s": 5.0})
    p = prepare_dataset(t, channels, mapping, whole)
    assert p.u_val.size - p.n_warmup == 2000  # 3 s to the last sample, after the warm-up before the range
