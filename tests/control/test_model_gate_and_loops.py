"""Issue 12 regressions without a cruise design: the model quality gate (defect 1), one
operating point per paper run (defect 2), validation loops at one rate (defect 6), the torque
PI tuned by the cruise rule (defect 9)."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from engine_core import check_stored_models, studies
from engine_core.config import PaperConfig, ValidationConfig, parse_run_config
from engine_core.control.loop import TorqueLoopPlant, analyse_pid
from engine_core.control.model_gate import check_model, fit_floor_percent
from engine_core.control.pid import PIDGains
from engine_core.control.validation import TorquePI, engine_loop, tune_torque_pi
from engine_core.errors import ConfigError, ModelQualityError
from engine_core.identification.metrics import FitReport
from engine_core.identification.n4sid import StateSpaceModel
from engine_core.identification.tf import TransferFunctionModel
from engine_core.runs import execute


def _ss(pole: float, fit: float) -> StateSpaceModel:
    """First-order discrete model at 100 Hz with a pole at z = ``pole`` and a held-out fit of ``fit`` %."""
    return StateSpaceModel(
        dt_s=0.01,
        a=np.array([[pole]]),
        b=np.array([[1.0]]),
        c=np.array([[1.0 - pole]]),
        d=np.zeros((1, 1)),
        x0=np.zeros(1),
        report=FitReport(fit_percent=fit, fit_percent_validation=fit),
    )


def test_fit_floor_follows_the_robustness_bound() -> None:
    assert fit_floor_percent(1.5) == pytest.approx(60.0)  # 1 - 1/(1 + Ms)
    assert fit_floor_percent(2.0) > fit_floor_percent(1.5)


@pytest.mark.parametrize(
    ("pole", "fit", "failed"),
    [
        (0.9, 95.0, None),
        (0.9, -54.0, "below the 60 % floor"),
        (1.0, 95.0, "stability boundary"),  # the 1500 rpm 10 deg model's pole at s = 0
        (0.99999, 95.0, "stability boundary"),  # a 1000 s time constant, beyond the 20 s record
        (1.02, 95.0, "unstable"),
    ],
)
def test_gate_on_constructed_discrete_models(pole: float, fit: float, failed: str | None) -> None:
    res = check_model(_ss(pole, fit), ms_max=1.5)
    assert res.passed == (failed is None)
    if failed:
        assert any(failed in f for f in res.failures), res.failures


def test_gate_on_a_continuous_model_and_its_simplification() -> None:
    # 3 poles / 1 zero with a slow pole-zero pair (-0.025, -0.056), as the 3 deg TF model has.
    den = np.polymul(np.polymul([1.0, 0.025], [1.0, 20.0]), [1.0, 40.0])
    tf = TransferFunctionModel(
        dt_s=0.01, num=np.array([10.0, 0.56]), den=den, report=FitReport(fit_percent=96.0, fit_percent_validation=96.0)
    )
    assert not check_model(tf, ms_max=1.5).passed  # the raw model has a 40 s pole
    assert check_model(tf, ms_max=1.5, slow_pair_rad_s=0.45).passed  # the pair the observer cancels is not designed on


def test_a_cruise_at_1500_rpm_fails_naming_point_model_check_and_fix() -> None:
    """Defect 1: a valid config ended in a raw NaN ValueError; its 10 deg model has a -54 % fit and a pole at s = 0."""
    cfg = parse_run_config(
        {
            "kind": "cruise",
            "speed_rpm": 1500,
            "schedule_throttle_deg": [10],
            "fixed_throttle_deg": 10,
            "duration_s": 2,
            "controllers": ["gain_scheduled"],
        }
    )
    out = execute(cfg)
    assert out.status == "failed"
    for text in (
        "10 deg scheduling point at 1500 rpm",
        "SS model",
        "below the 60 % floor",
        "stability boundary",
        "Fix:",
        "excitation.amplitude_deg",
    ):
        assert text in out.reason, out.reason


def test_stored_models_failing_the_gate_are_refused_when_posted() -> None:
    bad = _ss(1.0, -54.0).with_offsets(10.0, 95.0)
    doc = {
        "kind": "cruise",
        "schedule_throttle_deg": [10.0],
        "fixed_throttle_deg": 10.0,
        "model_ids": ["a"],
        "models": [{"method": "ss", "model": bad.to_dict(), "operating_point": {"throttle_deg": 10.0, "speed_rpm": 2000.0}}],
    }
    with pytest.raises(ModelQualityError) as exc:
        check_stored_models(parse_run_config(doc))
    assert exc.value.field == "model_ids.0" and "stored model a" in exc.value.message and "Fix:" in exc.value.message


def test_paper_run_uses_one_operating_point(monkeypatch: pytest.MonkeyPatch) -> None:
    """Defect 2: {"kind": "paper", "speed_rpm": 2500} used 2000 rpm models for identification and validation."""
    seen: dict[str, float] = {}

    def fake_identification(idc, on_progress=None, should_cancel=None):  # type: ignore[no-untyped-def]
        seen["identification_speed_rpm"] = idc.speed_rpm
        raise studies.StudyCancelled("stop after looking")

    monkeypatch.setattr(studies, "run_identification", fake_identification)
    with pytest.raises(studies.StudyCancelled):
        studies.paper_study(PaperConfig(kind="paper", speed_rpm=2500.0))
    assert seen["identification_speed_rpm"] == 2500.0

    def fake_validate(vcfg, models, u0, should_cancel=None, progress=None):  # type: ignore[no-untyped-def]
        seen["validation_speed_rpm"] = vcfg.speed_rpm
        raise studies.StudyCancelled("stop after looking")

    monkeypatch.setattr(studies, "identify_models", lambda *a, **k: ({m: None for m in ("ss", "narx", "hw", "tf")}, {}, []))
    monkeypatch.setattr(studies, "validate_models", fake_validate)
    with pytest.raises(studies.StudyCancelled):
        studies.paper_study(PaperConfig(kind="paper", speed_rpm=2500.0))
    assert seen["validation_speed_rpm"] == 2500.0


def _torque_model() -> StateSpaceModel:
    """Throttle -> torque, 13 Nm/deg through a 50 ms lag and 40 ms of delay, at 100 Hz (the 5 deg point's shape)."""
    sys = ct.ss(ct.sample_system(ct.tf([13.0], [0.05, 1.0]), 0.01))
    return StateSpaceModel(
        dt_s=0.01,
        a=np.asarray(sys.A),
        b=np.asarray(sys.B),
        c=np.asarray(sys.C),
        d=np.asarray(sys.D),
        x0=np.zeros(1),
        input_delay=4,
        report=FitReport(fit_percent=97.0),
    )


def test_torque_pi_is_tuned_by_the_cruise_rule() -> None:
    """Defect 9: the validation PI comes from max ki under Ms <= 1.5, not kp 0.01 / ki 0.5 by hand."""
    model = _torque_model()
    pi = tune_torque_pi(model, 1.5)
    assert pi.source == "tuned" and pi.ms is not None and 1.4 < pi.ms <= 1.5 * 1.001
    rep = analyse_pid(TorqueLoopPlant(model.to_control()), PIDGains(pi.kp_deg_per_nm, pi.ki_deg_per_nm_s, 0.0))
    assert rep.stable and rep.ms == pytest.approx(pi.ms, rel=1e-2)
    with pytest.raises(ConfigError) as exc:
        parse_run_config({"kind": "validation", "kp_deg_per_nm": 0.01})
    assert exc.value.field == "ki_deg_per_nm_s"


def test_engine_loop_runs_the_pi_at_the_models_rate_with_its_delay() -> None:
    """Defect 6: the engine loop's throttle changes only every model sample (10 ms), as the model loop's does."""
    cfg = ValidationConfig(kind="validation", kp_deg_per_nm=0.03, ki_deg_per_nm_s=0.5)
    out = engine_loop(
        cfg, TorquePI(0.03, 0.5, "hand-set"), 5.0, ((0.0, 50.0), (0.5, 54.0), (1.0, 54.0)), seed=0, control_dt_s=0.01
    )
    thr = out["throttle_deg"]
    changes = np.flatnonzero(np.diff(thr) != 0.0) + 1
    assert len(changes) > 10 and np.all(changes % 10 == 0)
