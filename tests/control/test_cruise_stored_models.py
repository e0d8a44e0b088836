"""A cruise run can schedule on stored models: the models a cruise run stores, fed back, rebuild its design."""

from __future__ import annotations

import pytest

from engine_core.config import CruiseConfig, RampLoad
from engine_core.errors import ConfigError
from engine_core.stored_models import stored_scheduling_models
from engine_core.studies import cruise_study

SHORT = {
    "duration_s": 6.0,
    "controllers": ["gain_scheduled_dob"],
    "load": RampLoad(type="ramp", start_nm=20.0, end_nm=50.0, start_s=1.0, end_s=4.0),
}


@pytest.fixture(scope="module")
def first_run() -> tuple[dict, list[dict]]:
    summary, _, _, models = cruise_study(CruiseConfig(**SHORT))
    return summary, models


def test_stored_models_of_a_cruise_run_rebuild_its_design_exactly(first_run: tuple[dict, list[dict]]) -> None:
    summary, models = first_run
    assert sorted(m["name"] for m in models) == sorted(
        f"{k} @ {a} deg / 2000 rpm (cruise design)" for a in (3, 5, 10) for k in ("ss", "tf")
    )
    ids = [f"m{k}" for k in range(len(models))]
    again, _, _, new_models = cruise_study(CruiseConfig(**SHORT, model_ids=ids, models=models))
    assert new_models == []  # nothing was identified, so nothing new is stored
    for p0, p1 in zip(summary["design"]["points"], again["design"]["points"], strict=True):
        assert p1["model_source"] == "stored models" and p0["model_source"] == "identified"
        assert p1["gains"] == p0["gains"]  # the same models give the same tuning, bit for bit
        assert p1["ms_with_dob_scheduled"] == p0["ms_with_dob_scheduled"]
    assert again["metrics"] == summary["metrics"]


def test_points_without_stored_models_are_identified(first_run: tuple[dict, list[dict]]) -> None:
    _, models = first_run
    at_3 = [m for m in models if m["operating_point"]["throttle_deg"] == 3.0]
    found = stored_scheduling_models(CruiseConfig(**SHORT, model_ids=["a", "b"], models=at_3))
    assert list(found) == [3.0] and found[3.0][2]["model_ids"] == (["a", "b"] if at_3[0]["method"] == "ss" else ["b", "a"])


def test_bad_stored_model_sets_name_the_entry(first_run: tuple[dict, list[dict]]) -> None:
    _, models = first_run
    ss3 = next(m for m in models if m["method"] == "ss" and m["operating_point"]["throttle_deg"] == 3.0)
    cases = [
        ([ss3], "model_ids", "has a ss model only"),
        ([ss3, ss3], "model_ids.1", "second ss model"),
        ([{**ss3, "method": "narx"}], "model_ids.0", "narx model"),
        ([{**ss3, "operating_point": {"throttle_deg": 3.0, "speed_rpm": 2500.0}}], "model_ids.0", "2500 rpm"),
        ([{"method": "ss", "model": {"method": "ss"}}], "model_ids.0", "not a stored model"),
    ]
    for docs, field, text in cases:
        with pytest.raises(ConfigError) as exc:
            stored_scheduling_models(CruiseConfig(**SHORT, model_ids=[f"id{k}" for k in range(len(docs))], models=docs))
        assert exc.value.field == field and text in str(exc.value), (field, str(exc.value))
    with pytest.raises(ConfigError) as exc:
        stored_scheduling_models(CruiseConfig(**SHORT, schedule_throttle_deg=[4.0, 5.0], model_ids=["x", "y"], models=[ss3, ss3]))
    assert exc.value.field == "model_ids.0" and "not a scheduling point" in str(exc.value)
