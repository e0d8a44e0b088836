"""The closed-loop experiment on the bench: torque reconstruction floors and model fits."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import parse_run_config
from engine_core.identification.experiment import default_amplitude_deg, run_identification
from engine_core.runs import execute


@pytest.mark.parametrize(("noise_rpm", "floor_nm"), [(0.0, 0.1), (0.5, 0.5)])
def test_reconstructed_torque_matches_filtered_true_torque(noise_rpm: float, floor_nm: float) -> None:
    """Eq. 17 against the simulator's own torque through the same G_filter (issue floors)."""
    res = run_identification(parse_run_config(
        {"kind": "identification", "methods": ["hw"], "validation": ["steps"], "noise": {"speed_noise_rpm": noise_rpm}}))
    rec = res["summary"]["reconstruction"]
    # Measured here: 0.058 Nm without noise, 0.149 Nm with 0.5 rpm (15 Hz, 2nd order).
    assert rec["filtered_rms_nm"] < floor_nm
    assert rec["raw_rms_nm"] > rec["filtered_rms_nm"]  # the raw gap is mostly the filter's own lag
    hw = res["summary"]["methods"]["hw"]
    # Held-out steps: measured 97.9 % (no noise), 97.8 % (0.5 rpm); paper's HW figure is 94.65 %.
    assert hw["fit_percent_steps"] > 94.65


def test_default_amplitude_follows_the_local_gain() -> None:
    a3 = default_amplitude_deg(parse_run_config({"kind": "identification", "throttle_deg": 3.0}))
    a10 = default_amplitude_deg(parse_run_config({"kind": "identification", "throttle_deg": 10.0}))
    assert a10 > 1.8 * a3  # plant.md §4a: gain 12.7 Nm/deg at 3 deg vs 5.1 at 10 deg


def test_identification_run_kind_stores_models_and_ss_zeros() -> None:
    out = execute(parse_run_config({"kind": "identification", "methods": ["ss"], "validation": ["chirp"]}))
    assert out.status == "succeeded"
    assert out.models and out.models[0]["method"] == "ss"
    ss = out.summary["methods"]["ss"]
    # The 2nd-order SS model is non-minimum phase: its zeros outside the unit circle
    # approximate the torque delay (the paper's remark; the reason the DOB uses a TF model).
    assert not ss["minimum_phase"]
    assert max(np.hypot(*z) for z in ss["zeros"]) > 1.0
    assert ss["fit_percent_chirp"] > 91.57  # the paper's SS fit
    assert len(out.channels["torque_reconstructed_nm"]) == len(out.channels["time_s"])
