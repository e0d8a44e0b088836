"""engine_core.summaries on constructed channels (the oracle is arithmetic on known arrays)."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core import BenchSummary, summarize_channels


def _channels(n: int) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    return {
        "time_s": t,
        "speed_rpm": 2000 + 10 * np.sin(t),
        "speed_error_rpm": -3 * np.cos(t),
        "engine_torque_nm": np.where(t < t[-1] - 1.0, 20.0, 50.0) if n else t,
        "dyno_torque_nm": np.full(n, -48.0),
    }


def test_summary_of_a_constructed_record() -> None:
    s = summarize_channels(_channels(3000), trip_time_s=2.5)
    assert s.n_samples == 3000 and isinstance(s.n_samples, int) and s.duration_s == pytest.approx(3.0)
    t = np.arange(3000) * 1e-3
    assert s.max_speed_rpm == pytest.approx((2000 + 10 * np.sin(t)).max()) and s.final_speed_rpm == pytest.approx(
        2000 + 10 * np.sin(2.999)
    )
    assert s.max_abs_speed_error_rpm == pytest.approx(3.0)
    assert s.mean_engine_torque_last_1s_nm == pytest.approx(50.0)  # the last 1000 samples are all 50 Nm
    assert s.mean_dyno_torque_last_1s_nm == -48.0 and s.trip_time_s == 2.5


def test_empty_record_has_counts_only_and_the_model_refuses_unknown_fields() -> None:
    s = summarize_channels(_channels(0))
    assert s.model_dump(exclude_none=True) == {"n_samples": 0, "duration_s": 0.0}
    with pytest.raises(ValueError, match="extra"):
        BenchSummary.model_validate({"n_samples": 1, "duration_s": 0.001, "speed": 1.0})
