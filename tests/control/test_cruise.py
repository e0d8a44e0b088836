"""Cruise control on the bench: the issue's floors, with the prototype's figures as context.

All floors are for both paper ramps at the default Ms <= 1.5 (issue 4); the measured
figures of this implementation are printed by ``bench/bench_paper.py``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from engine_core.config import PAPER_RAMP_DOWN, PAPER_RAMP_UP, CruiseDesignConfig, NoiseConfig, StepsLoad
from engine_core.control.cruise import CONTROLLER_LABELS, CruiseDesign, design_cruise, simulate_cruise
from engine_core.control.robustness import robustness_study

RAMPS = {"ramp_up": PAPER_RAMP_UP, "ramp_down": PAPER_RAMP_DOWN}


@pytest.fixture(scope="module")
def design() -> CruiseDesign:
    return design_cruise(CruiseDesignConfig())


@pytest.fixture(scope="module")
def metrics(design: CruiseDesign) -> dict:
    out: dict = {}
    for name, load in RAMPS.items():
        out[name] = {
            k: simulate_cruise(design, k, load)[1]
            for k in (
                "fixed_pid",
                "gain_scheduled",
                "gain_scheduled_dob",
                "gain_scheduled_dob_measured",
                "gain_scheduled_matched_ms",
            )
        }
    return out


def test_every_scheduling_point_is_stable_and_meets_the_bound(design: CruiseDesign) -> None:
    for p in design.points:
        assert p.report.stable
        assert p.report.ms <= 1.5 * 1.001
        assert all(abs(z) < 1.0 for z in p.report.closed_loop_poles)
    assert design.fixed_report.stable and design.fixed_report.ms <= 1.5 * 1.001
    # The same bound for the fixed PID: tuned at 5 deg, it equals the 5 deg scheduled gains.
    assert design.fixed_gains == design.points[1].gains


@pytest.mark.parametrize("ramp", list(RAMPS))
def test_gain_scheduling_beats_the_fixed_pid(metrics: dict, ramp: str) -> None:
    m = metrics[ramp]
    assert m["gain_scheduled"]["max_deviation_rpm"] <= 25.0  # floor; prototype 14.6 / 14.2
    assert m["gain_scheduled"]["max_deviation_rpm"] < m["fixed_pid"]["max_deviation_rpm"]


@pytest.mark.parametrize("ramp", list(RAMPS))
def test_disturbance_observer_floors(metrics: dict, ramp: str) -> None:
    gs, dob = metrics[ramp]["gain_scheduled"], metrics[ramp]["gain_scheduled_dob"]
    assert dob["max_deviation_rpm"] <= 10.0  # floor; prototype 4.8
    assert dob["rmse_rpm"] <= 2.0  # floor; prototype 0.66
    assert dob["max_deviation_rpm"] <= 0.6 * gs["max_deviation_rpm"]  # >= 40 % reduction
    assert dob["rmse_rpm"] <= 0.5 * gs["rmse_rpm"]  # >= 50 % reduction
    assert metrics[ramp]["gain_scheduled_dob_measured"]["max_deviation_rpm"] < gs["max_deviation_rpm"]


def test_dob_with_encoder_noise_keeps_max_deviation_within_10_rpm() -> None:
    noisy = design_cruise(CruiseDesignConfig(noise=NoiseConfig(speed_noise_rpm=0.5)))
    for load in RAMPS.values():
        _, m = simulate_cruise(noisy, "gain_scheduled_dob", load, seed=1)
        assert m["max_deviation_rpm"] <= 10.0


def test_load_steps_are_rejected_and_reported(design: CruiseDesign) -> None:
    steps = StepsLoad(type="steps", initial_nm=20.0, steps=[(2.0, 50.0), (12.0, 30.0)])
    res, m = simulate_cruise(design, "gain_scheduled_dob", steps, duration_s=20.0)
    assert res.status == "succeeded" and m["recovered"]
    assert abs(res.channels["speed_rpm"][-1] - 2000.0) < 2.0  # integral action removes the steady error


def test_observer_costs_robustness(design: CruiseDesign) -> None:
    """The DOB trades robustness for rejection: the combined loop's Ms exceeds the PID's."""
    for j, p in enumerate(design.points):
        assert design.observer_ms["single"][j] > p.report.ms
    assert np.isfinite(design.observer_ms["scheduled"]).all()


# --- the control review's defects (issue 12), on the module's design -----------------------


def test_whole_command_obeys_the_rate_limit_with_noise(design: CruiseDesign) -> None:
    """Defect 3: PID + DOB together through the 200 deg/s limit (before: 899 deg/s with 2 rpm of noise)."""
    res, m = simulate_cruise(
        design, "gain_scheduled_dob", PAPER_RAMP_UP, duration_s=8.0, seed=1, noise=NoiseConfig(speed_noise_rpm=2.0)
    )
    rate = np.abs(np.diff(res.channels["throttle_command_deg"])) / 1e-3
    assert rate.max() <= design.config.throttle_rate_deg_per_s * (1 + 1e-9)
    assert m["max_throttle_rate_deg_per_s"] == pytest.approx(rate.max())


def test_one_anti_windup_for_pid_plus_dob(design: CruiseDesign) -> None:
    """Defect 4: with the throttle saturated at 8 deg through a 20 -> 80 -> 20 Nm step, the
    observer's compensation must not wind up: after the release GS + DOB overshoots no more
    than the anti-windup PID alone (before: 159 rpm; now 57 against the PID's 170)."""
    sat = dataclasses.replace(design, config=design.config.model_copy(update={"max_throttle_deg": 8.0}))
    load = StepsLoad(type="steps", initial_nm=20.0, steps=[(2.0, 80.0), (5.0, 20.0)])
    over = {}
    for kind in ("gain_scheduled", "gain_scheduled_dob"):
        res, m = simulate_cruise(sat, kind, load, duration_s=9.0)
        t, err = res.channels["time_s"], res.channels["speed_rpm"] - 2000.0
        assert m["saturation_time_s"] > 2.0  # the scenario does saturate
        over[kind] = err[t >= 5.0].max()
    assert over["gain_scheduled_dob"] <= over["gain_scheduled"]


def test_combined_loop_is_checked_at_and_between_points_and_flags_reach_the_summary(design: CruiseDesign) -> None:
    """Defect 5: every controller kind is checked at the points and on the interpolated grid."""
    s = design.summary()
    for kind in ("gain_scheduled", "gain_scheduled_dob", "gain_scheduled_matched_ms"):
        checks = s["checks"][kind]
        assert {c["throttle_deg"] for c in checks if c["on_grid"]} == {3.0, 5.0, 10.0}
        assert len([c for c in checks if not c["on_grid"]]) == 2 * 3 * 2  # 3 fractions x 2 segments x 2 neighbour models
        for on_grid, worst in ((True, s["controller_ms"][kind]), (False, s["controller_ms_between_points"][kind])):
            part = [c for c in checks if c["on_grid"] == on_grid]
            # an unstable loop has no Ms (null in JSON): then the worst is unbounded, and null too
            assert all((c["ms"] is None) == (not c["stable"]) for c in part)
            finite = [c["ms"] for c in part if c["ms"] is not None]
            assert worst == (None if len(finite) < len(part) else max(finite))
    n_flagged = sum(c["flagged"] for v in s["checks"].values() for c in v)
    assert len(s["flagged"]) == n_flagged
    for p, c in zip(s["points"], [c for c in s["checks"]["gain_scheduled_dob"] if c["on_grid"]], strict=True):
        assert p["dob_flagged"] == c["flagged"] and p["ms_with_dob"] == pytest.approx(c["ms"], rel=1e-9)
    assert all(p["dob_stable"] for p in s["points"])  # at the points themselves the design holds


def test_measured_load_dob_uses_the_same_model_choice(design: CruiseDesign) -> None:
    """Defect 7: one measured-load observer per scheduling point, each inverting that point's TF model."""
    obs = design.observers["measured"]
    assert design.config.dob.model == "scheduled" and len(obs) == len(design.points)
    for o, p in zip(obs, design.points, strict=True):
        num, den = o.measurement_filter
        assert np.polyval(num, 0.0) / np.polyval(den, 0.0) == pytest.approx(1.0 / p.tf_model.dc_gain, rel=1e-9)  # type: ignore[attr-defined]


@pytest.mark.parametrize("ramp", list(RAMPS))
def test_measured_load_dob_is_no_worse_than_the_unmeasured(metrics: dict, ramp: str) -> None:
    """Before: the measured DOB (single 5 deg model) had 5.56 / 6.14 rpm against 5.46 / 5.44 unmeasured."""
    m = metrics[ramp]
    assert m["gain_scheduled_dob_measured"]["max_deviation_rpm"] <= m["gain_scheduled_dob"]["max_deviation_rpm"]


def test_fairness_row_is_tuned_to_the_dobs_ms(design: CruiseDesign) -> None:
    """The GS PID retuned alone to each point's combined-loop Ms of PID + DOB."""
    assert design.matched is not None
    for j, rep in enumerate(design.matched_reports):
        assert design.observer_ms["scheduled"][j] * 0.99 <= rep.ms <= design.observer_ms["scheduled"][j] * 1.001


def test_effective_damping_exceeds_the_shaft_friction(design: CruiseDesign) -> None:
    """The engine's torque falls with speed: B_eff = B - dT/dw, several times Table 3's 0.089 Nm s/rad."""
    for p in design.points:
        assert p.identification["effective_damping_nms_per_rad"] > 3.0 * design.config.plant.shaft.friction_nms_per_rad


def test_robustness_study_in_a_process_pool_equals_the_serial_runs(design: CruiseDesign) -> None:
    """Scenarios are independent: two worker processes give the same table as one process, bit for bit."""
    pooled = robustness_study(design, workers=2, controllers=("gain_scheduled",))
    nominal = pooled["scenarios"]["nominal"]["controllers"]["gain_scheduled"]
    _, m = simulate_cruise(design, "gain_scheduled", PAPER_RAMP_UP, duration_s=pooled["duration_s"])
    assert nominal["max_deviation_rpm"] == m["max_deviation_rpm"] and nominal["rmse_rpm"] == m["rmse_rpm"]
    assert all(sc["controllers"]["gain_scheduled"]["status"] == "succeeded" for sc in pooled["scenarios"].values())


def test_design_warnings_name_every_controller_above_its_bound(design: CruiseDesign) -> None:
    """Flags of the combined-loop checks are a warning headline per controller, with its bound and its worst loop.

    Oracle: the checks themselves (flagged = Ms above the kind's bound or unstable), counted here independently.
    """
    kinds = ["fixed_pid", "gain_scheduled", "gain_scheduled_dob", "gain_scheduled_matched_ms"]
    lines = design.warnings(kinds)
    flagged = {k: [c for c in design.checks.get(k, ()) if c.flagged] for k in kinds}
    expected = [k for k in kinds if flagged[k]]
    assert len(lines) == len(expected) >= 1  # the default design exceeds its bounds between the points
    for k, line in zip(expected, lines, strict=True):
        bound = design.config.ms_max if k == "gain_scheduled" else design.config.dob.combined_ms_max
        for c in flagged[k]:  # every flagged check is above the bound the headline states, or unstable
            assert c.ms > bound or not c.stable
        worst = max(flagged[k], key=lambda c: (not c.stable, c.ms))
        assert line.startswith(f"{CONTROLLER_LABELS[k]}: {len(flagged[k])} of {len(design.checks[k])} checked loops")
        shown = f"{worst.ms:.2f}" if worst.stable else "unbounded (unstable)"
        assert f"Ms <= {bound:.2f}" in line and f"worst Ms {shown}" in line
        n_unstable = sum(not c.stable for c in flagged[k])
        assert (f"({n_unstable} unstable)" in line) == (n_unstable > 0)
    # a controller that was not run, or one without loop checks (the fixed PID), gives no warning
    assert design.warnings(["fixed_pid"]) == []
    assert all(not line.startswith("GS PID + DOB:") for line in design.warnings(["gain_scheduled"]))


def test_a_cruise_run_above_its_bound_succeeds_with_warnings_in_its_summary_and_reason() -> None:
    """The run is not failed, but its reason (the status line) and its typed summary say so."""
    from engine_core import execute, has_warnings, parse_run_config
    from engine_core.summaries import CruiseSummary

    cfg = parse_run_config({"kind": "cruise", "duration_s": 2, "controllers": ["gain_scheduled_dob"]})
    out = execute(cfg)
    assert out.status == "succeeded"
    summary = CruiseSummary.model_validate(out.summary)
    n_flagged = sum(c.flagged for c in summary.design.checks["gain_scheduled_dob"])
    assert n_flagged > 0 and len(summary.warnings) == 1 and summary.warnings[0].startswith("GS PID + DOB:")
    assert out.reason == f"succeeded with warnings (1): {summary.warnings[0]}"
    assert has_warnings(out.status, out.reason)
    assert not has_warnings("failed", out.reason) and not has_warnings("succeeded", "reached the session limit of 60 s")


def test_robustness_rows_at_the_throttle_rate_limit_are_explained(design: CruiseDesign) -> None:
    """Found in review: with 2 rpm of encoder noise GS + DOB deviated 102 rpm (5 rpm nominal) and nothing said why.
    The oracle is each row's own rate-limited share: a note exactly for the rows at the limit 5 % of the time or more."""
    from engine_core.control.robustness import RATE_LIMITED_NOTE_FRACTION

    study = robustness_study(design, workers=2, controllers=("gain_scheduled_dob",))
    rows = {name: sc["controllers"]["gain_scheduled_dob"] for name, sc in study["scenarios"].items()}
    limited = [name for name, r in rows.items() if r["rate_limited_fraction"] >= RATE_LIMITED_NOTE_FRACTION]
    assert "noise_2" in limited and "nominal" not in limited
    assert len(study["notes"]) == len(limited)
    assert any(n.startswith("2 rpm encoder noise, GS PID + DOB:") and "rate limit" in n for n in study["notes"])
    assert study["controller_ms_between_points"]["gain_scheduled_dob"] is None  # unstable between the points
