"""The robustness study's scenarios vary what they say through the config, and run in a process pool."""

from __future__ import annotations

import numpy as np
import pytest

from engine_core.config import PlantConfig
from engine_core.control.robustness import scenarios
from engine_core.plant.bench import friction_base_pa


def test_every_varied_parameter_is_a_config_field() -> None:
    base = PlantConfig()
    by_name = {s.name: s for s in scenarios(base, 2000.0)}
    assert len(by_name) == 11
    rel = {
        "inertia_-20": ("shaft.inertia_kgm2", 0.8),
        "inertia_+20": ("shaft.inertia_kgm2", 1.2),
        "friction_-20": ("shaft.friction_nms_per_rad", 0.8),
        "friction_+20": ("engine.aux_friction_factor", 1.2),
        "delay_-50": ("engine.induction_to_power_deg", 0.5),
        "delay_+50": ("engine.induction_to_power_deg", 1.5),
    }
    for name, (path, factor) in rel.items():
        part, field = path.split(".")
        plant = by_name[name].plant
        assert plant is not None
        assert getattr(getattr(plant, part), field) == pytest.approx(factor * getattr(getattr(base, part), field))
    # friction scales shaft and engine together
    f = by_name["friction_+20"].plant
    assert f is not None and f.shaft.friction_nms_per_rad == pytest.approx(1.2 * base.shaft.friction_nms_per_rad)
    assert by_name["noise_2"].noise is not None and by_name["noise_2"].noise.speed_noise_rpm == 2.0
    assert by_name["speed_second"].speed_rpm == 2500.0
    # found in review: it was 2500 rpm whatever the design's speed, so a 2500 rpm study ran its nominal case twice
    assert {s.name: s for s in scenarios(base, 2500.0)}["speed_second"].speed_rpm == 3000.0
    assert {s.name: s for s in scenarios(base, 3200.0)}["speed_second"].speed_rpm == 2700.0


def test_engine_friction_factor_reaches_the_plant() -> None:
    """Closed form: the speed part of FMEP is proportional to the factor (plant.md's friction model)."""
    rpm = np.array([1000.0, 2000.0, 3000.0])
    p1 = PlantConfig().to_params()
    p2 = PlantConfig(engine={"aux_friction_factor": 1.2}).to_params()  # type: ignore[arg-type]
    assert np.allclose(friction_base_pa(p2, rpm), 1.2 * friction_base_pa(p1, rpm), rtol=1e-12)
