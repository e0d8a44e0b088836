"""The closed-loop experiment on the bench: torque reconstruction floors and model fits."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from engine_core.config import parse_run_config
from engine_core.identification.experiment import default_amplitude_deg, run_identification
from engine_core.runs import execute

#: Held-out fit floors of the issue (chirp and steps), per speed-noise level [rpm].
FIT_FLOORS = {0.0: {"ss": 93.0, "narx": 97.0, "hw": 95.0}, 0.5: {"ss": 90.0, "narx": 95.0, "hw": 93.0}}


@pytest.fixture(scope="module", params=[0.0, 0.5], ids=["no-noise", "noise-0.5rpm"])
def bench_run(request: pytest.FixtureRequest) -> tuple[float, dict[str, Any]]:
    """The default experiment (all methods, both held-out records), once per noise level."""
    noise = float(request.param)
    return noise, run_identification(parse_run_config({"kind": "identification", "noise": {"speed_noise_rpm": noise}}))


def test_heldout_fit_floors_on_the_bench(bench_run: tuple[float, dict[str, Any]]) -> None:
    """Issue floors on the held-out down-sweep chirp and throttle steps.

    Measured (chirp/steps): no noise SS 98.3/97.6, NARX 99.6/97.9, HW 99.2/98.3;
    0.5 rpm SS 96.9/97.1, NARX 97.4/97.3, HW 97.3/97.8 (100 Hz, nk = 4 picked automatically).
    """
    noise, res = bench_run
    methods = res["summary"]["methods"]
    for method, floor in FIT_FLOORS[noise].items():
        for record in ("chirp", "steps"):
            assert methods[method][f"fit_percent_{record}"] >= floor, (method, record)
        assert methods[method]["input_delay_samples"] == 4  # 40 ms: 30 ms dead time + ETC lag
    # The DOB's transfer function: minimum phase with the delay explicit, decent fit (97.5/96.9 and 96.4/96.5).
    tf = methods["tf"]
    assert tf["minimum_phase"] and tf["input_delay_s"] == pytest.approx(0.04)
    assert min(tf["fit_percent_chirp"], tf["fit_percent_steps"]) > 94.0
    # The 2nd-order SS part stays non-minimum phase (zeros 0.52 +/- 1.35j, |z| = 1.45).
    assert not methods["ss"]["minimum_phase"]


def test_reconstructed_torque_matches_filtered_true_torque(bench_run: tuple[float, dict[str, Any]]) -> None:
    """Eq. 17 against the simulator's own torque through the same G_filter (issue floors)."""
    noise, res = bench_run
    floor_nm = {0.0: 0.1, 0.5: 0.5}[noise]
    rec = res["summary"]["reconstruction"]
    # Measured here: 0.058 Nm without noise, 0.149 Nm with 0.5 rpm (15 Hz, 2nd order).
    assert rec["filtered_rms_nm"] < floor_nm
    assert rec["raw_rms_nm"] > rec["filtered_rms_nm"]  # the raw gap is mostly the filter's own lag
    hw = res["summary"]["methods"]["hw"]
    # Held-out steps: measured 98.3 % (no noise), 97.8 % (0.5 rpm); paper's HW figure is 94.65 %.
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
    # The 2nd-order SS model is non-minimum phase: even with the 40 ms input delay explicit,
    # its zeros (0.52 +/- 1.35j at 100 Hz) lie outside the unit circle, approximating the
    # rest of the dead time and the ETC lag (the paper's remark; the DOB uses a TF model).
    assert not ss["minimum_phase"]
    assert max(np.hypot(*z) for z in ss["zeros"]) > 1.0
    assert ss["fit_percent_chirp"] > 91.57  # the paper's SS fit
    model = out.models[0]["model"]
    assert model["params"]["input_delay"] == ss["input_delay_samples"] == 4
    assert model["report"]["order"] == 2  # the paper's 2nd-order model, plus the delay chain
    assert len(out.channels["torque_reconstructed_nm"]) == len(out.channels["time_s"])


def test_the_summary_meets_its_published_contract(bench_run: tuple[float, dict[str, Any]]) -> None:
    """The experiment's summary validates as IdentificationSummary; a drifted key is refused."""
    from engine_core import IdentificationSummary

    _, res = bench_run
    typed = IdentificationSummary.model_validate(res["summary"])
    assert set(typed.methods) == {"ss", "narx", "hw", "tf"} and typed.methods["ss"].fit_percent_chirp is not None
    drifted = {**res["summary"], "methods": {"ss": {**res["summary"]["methods"]["ss"], "fit_chirp": 1.0}}}
    with pytest.raises(ValueError, match="fit_chirp"):
        IdentificationSummary.model_validate(drifted)
