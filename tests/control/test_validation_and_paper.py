"""Closed-loop validation (Fig. 15) and the one-command paper run."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from engine_core.config import IdentificationConfig, ValidationConfig, parse_run_config
from engine_core.control.validation import SEQUENCES, TorquePI, model_loop, oscillates
from engine_core.paper_report import paper_table_text
from engine_core.runs import execute

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class _Stepper:
    pole: float
    gain: float
    y: float = 0.0

    def step(self, u_k: float) -> float:
        self.y = self.pole * self.y + self.gain * u_k
        return self.y


@dataclass
class FirstOrderModel:
    """A test double with the model interface the loop needs (dt, offsets, stepper)."""

    pole: float
    gain: float
    dt_s: float = 0.01
    u_offset: float = 5.0
    y_offset: float = 49.6

    def make_stepper(self) -> _Stepper:
        return _Stepper(self.pole, self.gain)


def test_a_stable_first_order_model_tracks_the_reference() -> None:
    # DC gain 13 Nm/deg like the engine at 5 deg; PI defaults of ValidationConfig.
    y, _, diverged = model_loop(FirstOrderModel(0.85, 13.0 * 0.15), TorquePI(0.01, 0.5), SEQUENCES["60_74_nm"])
    assert not diverged
    assert y[-1] == pytest.approx(74.0, abs=0.1)  # integral action removes the error


def test_an_unstable_model_is_flagged_not_crashed() -> None:
    y, _, diverged = model_loop(FirstOrderModel(1.05, 1.0), TorquePI(0.01, 0.5), SEQUENCES["60_74_nm"])
    assert diverged and np.isnan(y[-1])


def test_oscillation_flag_on_synthetic_signals() -> None:
    pts = SEQUENCES["60_74_nm"]
    t = np.arange(0.0, 9.0, 0.01)
    ref = np.where(t >= 5.0, 74.0, 60.0)
    calm = ref.copy()
    ringing = ref + 3.0 * np.sin(2 * np.pi * 2.0 * t)
    assert not oscillates(t, calm, ref, pts, calm)
    assert oscillates(t, ringing, ref, pts, calm)


def test_validation_run_kind_reports_rmse_per_sequence_and_model() -> None:
    out = execute(
        ValidationConfig(
            methods=["ss", "hw"], sequences=["60_74_nm", "63_64_nm"], user_steps=[(0.0, 40.0), (2.0, 45.0), (5.0, 45.0)]
        )
    )
    assert out.status == "succeeded"
    from engine_core import ValidationSummary

    assert ValidationSummary.model_validate(out.summary).pi.control_dt_s > 0  # stored as its published contract
    rmse = out.summary["rmse"]
    assert set(rmse) == {"60_74_nm", "63_64_nm", "user"}
    for seq in rmse.values():
        for m in ("ss", "hw"):
            assert not seq[m]["oscillating"]
    # Paper Tables 6-7: SS 0.52 / 0.0126, HW 0.43 / 0.0405 Nm; measured here ~0.5 and ~0.03.
    assert rmse["60_74_nm"]["ss"]["rmse_nm"] < 1.0
    assert rmse["63_64_nm"]["hw"]["rmse_nm"] < 0.1
    assert {"engine_torque_nm", "ss_torque_nm", "hw_torque_nm", "torque_reference_nm", "sequence_index"} <= set(out.channels)


def test_cruise_config_rejects_a_load_outside_the_dyno_envelope() -> None:
    with pytest.raises(ValueError) as exc:
        parse_run_config({"kind": "cruise", "load": {"type": "constant", "torque_nm": 120.0}})
    assert exc.value.field == "load" and "94.5" in exc.value.message  # type: ignore[attr-defined]


def test_paper_run_prints_the_documented_json(tmp_path: Path) -> None:
    cfg = tmp_path / "paper.json"
    cfg.write_text(json.dumps({"kind": "paper"}))
    res = subprocess.run(
        [sys.executable, "-m", "server.cli", "run", str(cfg), "--json"], capture_output=True, text=True, cwd=ROOT
    )
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout)
    for m in ("ss", "narx", "hw"):
        assert doc["identification"][m]["fit_percent"] > 95.0
        assert "rmse_nm" in doc["validation"]["full_range"][m]
    assert set(doc["validation"]) == {"full_range", "60_74_nm", "63_64_nm"}
    for ramp in ("ramp_up", "ramp_down"):
        for c in (
            "fixed_pid",
            "gain_scheduled",
            "gain_scheduled_dob",
            "gain_scheduled_dob_measured",
            "gain_scheduled_matched_ms",
        ):
            assert {"max_deviation_rpm", "rmse_rpm", "ms", "ms_between_points"} <= set(doc["cruise"][ramp][c])
        # the fairness row is tuned to the DOB's combined Ms at the points
        assert doc["cruise"][ramp]["gain_scheduled_matched_ms"]["ms"] == pytest.approx(
            doc["cruise"][ramp]["gain_scheduled_dob"]["ms"], rel=0.01
        )
        # The paper's own figures stay as the line not to fall behind (Tables 8-9).
        assert (
            doc["cruise"][ramp]["gain_scheduled_dob"]["max_deviation_rpm"]
            < doc["paper"]["cruise"][ramp]["gain_scheduled_dob"]["max_deviation_rpm"]
        )
        assert (
            doc["cruise"][ramp]["gain_scheduled_dob"]["rmse_rpm"] < doc["paper"]["cruise"][ramp]["gain_scheduled_dob"]["rmse_rpm"]
        )
    assert doc["elapsed_s"] > 0.0
    assert doc["operating_point"]["speed_rpm"] == 2000.0 and doc["validation_pi"]["source"] == "tuned"
    rob = doc["robustness"]["scenarios"]
    assert len(rob) == 11 and all(
        set(sc["controllers"]) == {"gain_scheduled", "gain_scheduled_dob", "fixed_pid"} for sc in rob.values()
    )
    assert set(doc["comparison_notes"]) == {"cruise", "validation", "validation_rmse", "rmse"}
    text = paper_table_text(doc)
    assert "ratio" in text and "Robustness" in text and "GS PID at the DOB's Ms" in text and "0.089 Nm·s/rad" in text


def test_study_runs_report_progress_and_honour_cancel() -> None:
    from engine_core.config import CruiseConfig

    seen: list[tuple[float, str]] = []
    calls = {"n": 0}

    def cancel_after_design() -> bool:
        calls["n"] += 1
        return any(msg.startswith("cruise") for _, msg in seen)

    out = execute(
        CruiseConfig(controllers=["gain_scheduled", "gain_scheduled_dob"]),
        on_progress=lambda f, m: seen.append((f, m)),
        should_cancel=cancel_after_design,
    )
    assert out.status == "cancelled" and "cruise" in out.reason
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and any("scheduling point" in m for _, m in seen)


def test_validation_cancel_and_bad_embedded_models() -> None:
    out = execute(ValidationConfig(sequences=["63_64_nm"]), should_cancel=lambda: True)
    assert out.status == "cancelled"
    bad = execute(ValidationConfig(sequences=["63_64_nm"], models=[{"method": "ss", "model": []}]))
    assert bad.status == "failed" and bad.reason.startswith("models.0:"), bad.reason


def test_validation_refuses_stored_models_of_another_speed() -> None:
    from engine_core.identification.experiment import run_identification

    res = run_identification(
        IdentificationConfig(speed_rpm=2500.0, methods=["ss"], validation=["steps"], excitation={"duration_s": 6.0})
    )
    doc = res["models"][0]
    assert doc["operating_point"] == {"throttle_deg": 5.0, "speed_rpm": 2500.0}
    out = execute(ValidationConfig(sequences=["63_64_nm"], model_ids=["m1"], models=[doc]))  # speed_rpm defaults to 2000
    assert out.status == "failed" and out.reason.startswith("model_ids.0:") and "2500 rpm" in out.reason, out.reason
